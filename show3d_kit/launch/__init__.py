"""The launch room: independent runs (rows x seeds) handed to submitit as jobs.

It sits above training/ and science/ and calls them; nothing below imports it.
``options`` says where and how jobs run, ``jobs`` is one picklable unit of work,
``executor`` submits jobs and waits for them, ``fanout`` turns ``train-all``,
``finetune --all-objects`` and ``science`` into jobs. submitit is the optional
``cluster`` extra: without it every command runs in process as before.
"""
