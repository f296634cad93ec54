"""The launch room: independent runs (rows x seeds, experts) handed to submitit as jobs.
``options`` says where and how jobs run, ``jobs`` is one picklable unit of work,
``executor`` submits jobs and waits for them, ``fanout`` turns ``train-all``,
``finetune --all-objects`` and ``science`` into jobs. submitit is the optional
``cluster`` extra: without it every command runs in process. It may import
experiments/, science/, training/ and the top-level modules; only cli/ imports it."""
