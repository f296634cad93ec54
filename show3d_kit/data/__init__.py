"""The data stage: the official mirror's reader, the official manifests, GLB meshes, the
label rule, ingest, the parquet schemas, the frame store, its settings per scale and ``extract``, manifest
subsampling, and the synthetic mirror (synth/). It may import the top-level modules
(synth/ also geometry/); nothing of the models."""
