"""The submission's core: the prediction file, the official JSON-lines rows, ensembles,
the zip and its validation. It may import data/ (the manifest schema) and the
top-level modules; never torch."""
