"""The five model variants of the JSSR paper's Table 1 and their losses; how a variant
becomes a model is :mod:`show3d_kit.models.registry` (``VARIANTS``, ``ModelConfig``,
``build_model``, the training stages' ``ModelFactory``). It may import geometry/ and the
top-level modules; never data/ or features/: a model reads no files but its weights."""
