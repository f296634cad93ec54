"""The five model variants of the JSSR paper's Table 1 and their losses.

Public API in :mod:`show3d_kit.models.registry`: ``VARIANTS``, ``ModelConfig``,
``load_model_config``, ``build_model``.
"""
