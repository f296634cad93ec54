"""The frozen-encoder feature store: its format and reader (:mod:`.store`) and the stage
that writes it (:mod:`.encode`, ``show3d-kit features``). It may import data/ (the frame
store), models/ (the encoder) and the top-level modules; datasets/ reads it."""
