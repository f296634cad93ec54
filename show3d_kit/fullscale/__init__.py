"""Full-scale tools that run the kit's own commands: the rehearsal of the whole full-scale
path on a CPU (:mod:`.rehearse`, ``show3d-kit rehearse``, ``make rehearse-full``) and the
settings it shares with the Makefile (:mod:`.settings`). It may import the top-level
modules only: it runs the kit's commands as processes."""
