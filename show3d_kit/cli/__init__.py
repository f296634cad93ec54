"""The ``show3d-kit`` command line: thin commands, one stage function each."""
