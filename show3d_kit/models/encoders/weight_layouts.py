"""Checkpoint key layouts and their conversion to the names of a timm encoder.

A layout is recognised from the key names alone (:func:`detect_layout`):

- ``timm``: the target model's own names (also torchvision's ResNet-50, whose
  names timm's ``resnet50`` shares one for one);
- ``meta-dinov3``: Meta's DINOv3 release (``storage_tokens``, ``mask_token``,
  ``blocks.N.ls1.gamma``/``ls2.gamma``, ``attn.qkv.bias_mask``,
  ``rope_embed.periods``, ``local_cls_norm``), converted by timm's own
  ``timm.models.eva.checkpoint_filter_fn`` after the checks timm does not make
  (see :func:`convert_meta_dinov3`);
- ``efficientnet-pytorch``: EfficientNet-PyTorch's names (``_conv_stem``,
  ``_blocks.N._expand_conv``, ``_bn0`` ...), mapped by :func:`convert_efficientnet_pytorch`
  (timm has no converter for it).

Every converter returns the tensors under the target's names, the source keys
it dropped on purpose (with why) and the problems that make the file unfit.
"""

from __future__ import annotations

import contextlib
import io
import re
from collections.abc import Iterable
from dataclasses import dataclass, field

import torch
from torch import nn

LAYOUTS: tuple[str, ...] = ("timm", "meta-dinov3", "efficientnet-pytorch")

#: Keys that only Meta's DINOv3 release has (suffix or whole-key matches).
_META_MARKERS = ("storage_tokens", "mask_token", ".ls1.gamma", ".ls2.gamma", ".bias_mask")
#: EfficientNet-PyTorch's batch-norm epsilon (the TensorFlow default its weights were trained with).
EFFICIENTNET_PYTORCH_BN_EPS = 1e-3


@dataclass
class Conversion:
    """Source tensors under the target's names, plus what was dropped and why it cannot load."""

    state: dict[str, torch.Tensor]
    dropped: dict[str, str] = field(default_factory=dict)  # source key -> reason
    problems: list[str] = field(default_factory=list)


def detect_layout(keys: Iterable[str]) -> str:
    """The layout of a checkpoint from its (prefix-stripped) key names."""
    keys = list(keys)
    if any(k.startswith(("_conv_stem.", "_blocks.")) for k in keys):
        return "efficientnet-pytorch"
    if any(k == m or k.endswith(m) for k in keys for m in _META_MARKERS) or any(
        k.startswith(("rope_embed.", "local_cls_norm.")) for k in keys
    ):
        return "meta-dinov3"
    return "timm"


def convert(
    layout: str, sd: dict[str, torch.Tensor], net: nn.Module, unpruned_keys: tuple[str, ...]
) -> Conversion:
    if layout == "meta-dinov3":
        return convert_meta_dinov3(sd, net)
    if layout == "efficientnet-pytorch":
        return convert_efficientnet_pytorch(sd, net, unpruned_keys)
    return Conversion(dict(sd))


# -- Meta's DINOv3 -------------------------------------------------------------
def _meta_drop_reason(key: str) -> str | None:
    if key.endswith(".bias_mask"):
        return "Meta's K-bias mask (timm has no K bias)"
    if key == "mask_token":
        return "masked-image pretraining only"
    if key.startswith("local_cls_norm."):
        return "local-crop pretraining only (7B)"
    if key.startswith("projectors."):
        return "distillation projection head"
    if key.startswith("rope_embed."):
        return "RoPE periods (computed by the model; checked equal)"
    return None


def convert_meta_dinov3(sd: dict[str, torch.Tensor], net: nn.Module) -> Conversion:
    """Meta's DINOv3 names to timm's Eva names, through timm's ``checkpoint_filter_fn``.

    Checked first, because timm's converter would pass them silently: the RoPE
    periods equal the model's (same head width, base and schedule); the patch
    embedding has the model's shape (timm would resample it); a non-zero
    ``qkv.bias`` is not dropped into a model without a QKV bias (timm prints
    and skips it).
    """
    from timm.models import eva

    if not isinstance(net, eva.Eva):
        return Conversion(
            {},
            problems=[f"Meta DINOv3 weights need a DINOv3 (Eva) model, not {type(net).__name__}"],
        )
    out = Conversion({})
    out.dropped = {k: r for k in sd if (r := _meta_drop_reason(k)) is not None}
    own = net.state_dict()
    periods = sd.get("rope_embed.periods")
    rope = getattr(net, "rope", None)
    if periods is not None and isinstance(getattr(rope, "periods", None), torch.Tensor):
        mine = rope.periods.float().cpu()
        # Meta keeps the periods in the RoPE dtype (often bfloat16): compare at its precision.
        rtol = max(2 * torch.finfo(periods.dtype).eps, 1e-4) if periods.is_floating_point() else 0
        if periods.shape != mine.shape or not torch.allclose(periods.float(), mine, rtol=rtol):
            out.problems.append(
                f"rope_embed.periods {tuple(periods.shape)} differ from the model's RoPE periods {tuple(mine.shape)}"
            )
    patch = sd.get("patch_embed.proj.weight")
    if patch is not None and tuple(patch.shape) != tuple(own["patch_embed.proj.weight"].shape):
        out.problems.append(
            f"patch_embed.proj.weight is {tuple(patch.shape)}, the model expects {tuple(own['patch_embed.proj.weight'].shape)}"
        )
        return out
    has_q_bias = any(k.endswith("attn.q_bias") for k in own)
    nonzero = []
    for k, v in sd.items():
        if k.endswith("attn.qkv.bias") and not has_q_bias:
            if torch.count_nonzero(_used_qkv_bias(v, sd.get(k + "_mask"))):
                nonzero.append(k)
            out.dropped[k] = "QKV bias zero in its used Q and V parts (the model has none)"
    if nonzero:
        out.problems.append(
            f"{len(nonzero)} non-zero QKV biases ({nonzero[0]} ...) but the model has none "
            "(name the *_qkvb architecture)"
        )
    kept = {k: v for k, v in sd.items() if k not in out.dropped}
    # timm takes its DINOv3 branch only when ``storage_tokens`` is present: a file that
    # lacks it must still be renamed (and then be refused for the missing registers).
    probe = "storage_tokens" not in kept
    if probe:
        kept["storage_tokens"] = torch.empty(0)
    with contextlib.redirect_stdout(io.StringIO()):  # timm prints on a skipped bias
        out.state = eva.checkpoint_filter_fn(kept, net)
    if probe:
        out.state.pop("reg_token", None)
    return out


def _used_qkv_bias(bias: torch.Tensor, mask: torch.Tensor | None) -> torch.Tensor:
    """The parts of a Meta ``qkv.bias (3D,)`` a model would use: Q and V (timm's Eva has no
    K bias, and Meta masks it), times ``bias_mask`` where the file has one."""
    dim = bias.shape[-1] // 3
    used = bias.clone()
    used[..., dim : 2 * dim] = 0
    if mask is not None and mask.shape == bias.shape:
        used = used * mask.to(used.dtype)
    return used


def to_meta_dinov3(sd: dict[str, torch.Tensor], net: nn.Module) -> dict[str, torch.Tensor]:
    """timm Eva names to Meta's DINOv3 names: the inverse of :func:`convert_meta_dinov3`.

    For building test checkpoints (no download is possible here). Adds what Meta's
    files carry and timm drops: ``mask_token`` (1, D), the RoPE ``periods``, a
    ``qkv.bias`` (zeros where the model has none; K bias zero) with its ``bias_mask``.
    """
    out: dict[str, torch.Tensor] = {}
    dim = int(sd["cls_token"].shape[-1])
    for k, v in sd.items():
        k2 = k.replace("gamma_1", "ls1.gamma").replace("gamma_2", "ls2.gamma")
        k2 = k2.replace("reg_token", "storage_tokens")
        if k2.endswith("attn.q_bias") or k2.endswith("attn.v_bias"):
            continue
        out[k2] = v.clone()
        if k2.endswith("attn.qkv.weight"):
            base = k2[: -len("qkv.weight")]
            q = sd.get(k.replace("qkv.weight", "q_bias"), torch.zeros(dim))
            vb = sd.get(k.replace("qkv.weight", "v_bias"), torch.zeros(dim))
            out[base + "qkv.bias"] = torch.cat([q, torch.zeros(dim), vb])
            mask = torch.ones(3 * dim)
            mask[dim : 2 * dim] = 0.0
            out[base + "qkv.bias_mask"] = mask
    out["mask_token"] = torch.zeros(1, dim)
    out["rope_embed.periods"] = net.rope.periods.detach().clone()  # type: ignore[union-attr]
    return out


# -- EfficientNet-PyTorch ----------------------------------------------------------
#: Per-block names: (EfficientNet-PyTorch, timm) for the depthwise-separable first block
#: (no expansion) and for the inverted-residual blocks.
_DS_NAMES = {"_depthwise_conv": "conv_dw", "_bn1": "bn1", "_project_conv": "conv_pw", "_bn2": "bn2"}
_IR_NAMES = {
    "_expand_conv": "conv_pw",
    "_bn0": "bn1",
    "_depthwise_conv": "conv_dw",
    "_bn1": "bn2",
    "_project_conv": "conv_pwl",
    "_bn2": "bn3",
}
_SE_NAMES = {"_se_reduce": "se.conv_reduce", "_se_expand": "se.conv_expand"}
_TOP_NAMES = {
    "_conv_stem": "conv_stem",
    "_bn0": "bn1",
    "_conv_head": "conv_head",
    "_bn1": "bn2",
    "_fc": "classifier",
}


def _timm_blocks(keys: Iterable[str]) -> list[str]:
    """timm's block prefixes ``blocks.S.I`` in network order, from the unpruned key names."""
    seen: dict[tuple[int, int], None] = {}
    for k in keys:
        m = re.match(r"blocks\.(\d+)\.(\d+)\.", k)
        if m:
            seen[(int(m.group(1)), int(m.group(2)))] = None
    return [f"blocks.{s}.{i}" for s, i in sorted(seen)]


def convert_efficientnet_pytorch(
    sd: dict[str, torch.Tensor], net: nn.Module, unpruned_keys: tuple[str, ...]
) -> Conversion:
    """EfficientNet-PyTorch names to timm's EfficientNet names.

    The flat block index ``_blocks.N`` becomes timm's ``blocks.S.I`` in network order;
    a block with an ``_expand_conv`` is an inverted residual, one without the
    depthwise-separable first block. The file's weights were trained in TensorFlow:
    batch-norm epsilon 1e-3 and "same" padding (asymmetric at stride 2). A model with
    another epsilon or symmetric strided padding is refused (timm's ``tf_*`` models
    have both; the symmetric padding alone shifts the stride-8 features by 7 input
    pixels and changes them by about 100 % in relative L2).
    """
    out = Conversion({})
    eps = {m.eps for m in net.modules() if isinstance(m, nn.BatchNorm2d)}
    if eps and eps != {EFFICIENTNET_PYTORCH_BN_EPS}:
        out.problems.append(
            f"EfficientNet-PyTorch weights need BatchNorm eps {EFFICIENTNET_PYTORCH_BN_EPS:g}; "
            f"the model uses eps {sorted(eps)} (name the tf_ architecture, e.g. tf_efficientnet_lite0)"
        )
    from timm.layers import Conv2dSame

    symmetric = [
        n
        for n, m in net.named_modules()
        if isinstance(m, nn.Conv2d) and m.stride != (1, 1) and not isinstance(m, Conv2dSame)
    ]
    if symmetric:
        out.problems.append(
            f"EfficientNet-PyTorch weights need TF 'same' padding; {symmetric[0]} pads symmetrically "
            "(a shift of several pixels; name the tf_ architecture, e.g. tf_efficientnet_lite0)"
        )
    blocks = _timm_blocks(unpruned_keys)
    expanded = {
        int(m.group(1)) for k in sd if (m := re.match(r"_blocks\.(\d+)\._expand_conv\.", k))
    }
    for k, v in sd.items():
        m = re.match(r"_blocks\.(\d+)\.(_\w+?)\.(.+)$", k)
        if m:
            n, part, leaf = int(m.group(1)), m.group(2), m.group(3)
            names = dict(_IR_NAMES if n in expanded else _DS_NAMES, **_SE_NAMES)
            if n >= len(blocks) or part not in names:
                out.state[k] = v  # no such block or part: left unmapped (unexpected)
                continue
            out.state[f"{blocks[n]}.{names[part]}.{leaf}"] = v
            continue
        top, _, leaf = k.partition(".")
        out.state[f"{_TOP_NAMES[top]}.{leaf}" if top in _TOP_NAMES else k] = v
    return out
