"""What several commands share: click parameter types for numbers checked where they
enter, the options several commands take, and the ``--launcher`` options of the
commands that fan out. It may import launch/ (the launch options) and the top-level
modules."""
