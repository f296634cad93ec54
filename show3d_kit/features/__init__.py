"""The frozen-encoder feature store: its format and reader (:mod:`.store`) and the stage that
writes it (:mod:`.extract`, ``show3d-kit features``). Reads the frame store of
:mod:`show3d_kit.data` and the encoder of :mod:`show3d_kit.models`; feeds
:mod:`show3d_kit.training`."""
