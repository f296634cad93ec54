"""The compute plan (``show3d-kit plan``): what one variant costs before it runs: FLOPs
and peak memory of a fake training step, measured memory, the frame store's size on
disk. It may import training/ (its config), models/, data/ and the top-level modules."""
