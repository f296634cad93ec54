"""Inference: the predictions of a trained checkpoint for every row of a manifest, in world
millimetres (``show3d-kit predict``). It may import training/ (the checkpoint, the
request), datasets/, models/, submission/ (the prediction file), geometry/ and the
top-level modules."""
