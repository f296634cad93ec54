"""show3d-kit: the pipeline and local leaderboard kit for the SHOW3D Interaction Field Challenge."""

__version__ = "0.1.0"
