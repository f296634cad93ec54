"""Training: the loop and what one run needs (its config, optimiser and schedule, data
order, distributed set-up, checkpoints, resume and reuse checks, run records, tracking,
the requests of the training-side calls). It may import datasets/, models/, data/
(the frame store) and the top-level modules."""
