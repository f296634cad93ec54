"""The paper's experiments as runs of the training stage: the Table 1 ablation
(``train-all``) and the object-specific experts (``finetune``), each reusing a finished
run only for the request that made it. It may import training/, inference/,
evaluation/, submission/, models/, data/ and the top-level modules."""
