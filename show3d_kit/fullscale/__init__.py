"""Full-scale tools that run the kit's own commands: the rehearsal of the whole full-scale
path on a CPU (:mod:`.rehearse`, ``show3d-kit rehearse``, ``make rehearse-full``), whose
store is the Makefile's (:mod:`show3d_kit.data.store_settings`). It may import the top-level
modules and data/ (the store's settings) only: it runs the kit's commands as processes."""
