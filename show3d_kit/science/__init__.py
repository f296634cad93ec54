"""The science regime (``make science``): the ablation on a frozen pretrained encoder,
several seeds, step-wise paired confidence intervals, resolvability numbers and JSSR
diagnostics. It may import training/, inference/, datasets/, features/, models/,
evaluation/, submission/, geometry/ and the top-level modules."""
