"""The JSSR refinement stage (the paper's method section, after the two-view endpoints):
the calibrated epipolar search and the direct-epipolar parent (:mod:`.epipolar`,
``eq:epipolar-candidates`` ... ``eq:parent``), the hand-shared candidate support
(:mod:`.support`, 945 candidates), the surface selection (:mod:`.surface`,
``eq:pair-feature``, ``eq:surface-score``), the learned residual gate (:mod:`.gate`) and
the D4RT hook's per-depth logits made from a depth prior (:mod:`.aux_logits`). Its losses are in
:mod:`show3d_kit.models.losses` with the others. It may import models/, geometry/ and the
top-level modules.
"""
