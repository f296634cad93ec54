"""The ``show3d-kit`` command line: thin click commands, one module per area, each calling
one stage function. It may import every room (inside the commands, so that ``--help``
stays light); no room imports it."""
