"""What a training or prediction step sees: the torch datasets over a manifest and the
frame store (or a feature store) and paired flipping. It may import data/, features/,
models/, geometry/ and the top-level modules; training/, inference/ and science/ read it."""
