"""The fake training step of `show3d-kit plan`: FLOPs and estimated peak memory per variant.

Estimated (the default, seconds on the CPU, :func:`estimate_step`): the variant is built
on the meta device and given fake parameters (``FakeTensorMode``: shapes, dtypes and
devices, no storage and no arithmetic); on a fake micro-batch of the config's size (uint8
images, as the loader sends them) runs what the training loop's first two steps hold at
their peaks: the first AdamW update (foreach, as on a GPU), then a forward and loss under
bf16 autocast where the config trains in bf16, and the backward, beside AdamW's states.
The same pass counts the FLOPs (:data:`FLOP_FORMULAS`).
:class:`StepTracer`, a ``TorchDispatchMode``, counts the bytes of every storage an operator
creates until it is freed (a weak reference to the storage: what autograd saves for the
backward lives until the backward frees it) on top of the parameters, buffers and the
batch; the peak of that count is the estimate: weights, gradients, AdamW states and
activations together, as ``torch.cuda.max_memory_allocated`` sees them (without the
allocator's rounding and fragmentation). The fake step runs autocast on the CPU, whose
bf16 operator lists match CUDA's for what these models use (matrix products, convolution
and attention in bf16; normalisation and the losses in float32).
``tests/test_plan.py`` checks it against a real float32 measurement of a small config.
"""

from __future__ import annotations

import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any

import torch
from torch.utils import flop_counter
from torch.utils._python_dispatch import TorchDispatchMode
from torch.utils._pytree import tree_flatten

_ATEN = torch.ops.aten


def _cpu_attention_flops(q_shape, k_shape, v_shape, *args, out_shape=None, **kwargs) -> int:  # noqa: ANN001
    return flop_counter.sdpa_flop_count(q_shape, k_shape, v_shape)


def _cpu_attention_backward_flops(
    g_shape, q_shape, k_shape, v_shape, *args, out_shape=None, **kwargs
) -> int:  # noqa: ANN001
    return flop_counter.sdpa_backward_flop_count(g_shape, q_shape, k_shape, v_shape)


#: The FLOPs of each counted operator: torch's registry (``torch.utils.flop_counter``:
#: matrix products, convolutions, attention) and CPU flash attention, which torch's
#: registry does not know, with the formulas of its CUDA twin.
FLOP_FORMULAS: dict[Any, Any] = {
    **flop_counter.flop_registry,
    _ATEN._scaled_dot_product_flash_attention_for_cpu: flop_counter.shape_wrapper(
        _cpu_attention_flops
    ),
    _ATEN._scaled_dot_product_flash_attention_for_cpu_backward: flop_counter.shape_wrapper(
        _cpu_attention_backward_flops
    ),
}


class StepTracer(TorchDispatchMode):
    """Bytes of the live tensor storages, and FLOPs, of what runs under it.

    Bytes: those :meth:`add`-ed and those that operators create, each storage counted
    once however many views share it and until it dies (a weak reference's callback),
    so that what autograd saves for the backward counts exactly as long as the backward
    keeps it; ``peak_bytes`` is their maximum. FLOPs: each operator of
    :data:`FLOP_FORMULAS`, apart for the forward and the backward (operators that
    autograd's engine runs, the recomputation of checkpointed blocks included)."""

    def __init__(self) -> None:
        super().__init__()
        self.live_bytes = 0
        self.peak_bytes = 0
        self.forward_flops = 0
        self.backward_flops = 0
        self._refs: dict[int, weakref.ref] = {}

    def add(self, tensor: object) -> None:
        if not isinstance(tensor, torch.Tensor):
            return
        storage = tensor.untyped_storage()
        key = storage._cdata
        if key in self._refs:
            return
        size = storage.nbytes()

        def freed(_ref: weakref.ref, key: int = key, size: int = size) -> None:
            self.live_bytes -= size
            self._refs.pop(key, None)

        self._refs[key] = weakref.ref(storage, freed)
        self.live_bytes += size
        self.peak_bytes = max(self.peak_bytes, self.live_bytes)

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):  # noqa: ANN001, ANN204
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        formula = FLOP_FORMULAS.get(func._overloadpacket)
        if formula is not None:
            flops = int(formula(*args, **kwargs, out_val=out))
            if torch._C._current_graph_task_id() == -1:
                self.forward_flops += flops
            else:
                self.backward_flops += flops
        for tensor in tree_flatten(out)[0]:
            self.add(tensor)
        return out


@dataclass(frozen=True)
class StepEstimate:
    """What :func:`estimate_step` found, in bytes."""

    #: Peak of every live tensor over the steps: the figure ``max_memory_allocated`` gives.
    peak_bytes: int
    #: Parameters and buffers (the model as built).
    model_bytes: int
    #: The micro-batch as it arrives from the loader.
    batch_bytes: int
    #: AdamW's states after the steps (zero without the optimizer).
    optimizer_bytes: int
    #: FLOPs of the micro-batch's forward (with the loss) and backward.
    forward_flops: int
    backward_flops: int

    def flops_per_sample(self, micro_batch: int) -> dict[str, int]:
        """Forward, backward and total FLOPs of one sample (every counted operator is
        linear in the batch)."""
        forward, backward = self.forward_flops // micro_batch, self.backward_flops // micro_batch
        return {"forward": forward, "backward": backward, "total": forward + backward}

    def plan_entry(self, micro_batch: int, bf16: bool) -> dict[str, Any]:
        """The plan's memory keys (``variants.<V>`` of the JSON)."""
        return {
            "peak_memory_bytes": self.peak_bytes,
            "memory_device": "estimate",
            "memory_method": (
                "estimated on fake tensors (FakeTensorMode): the peak of the live tensors'"
                f" bytes over a training step at micro-batch {micro_batch}"
                f"{' under bf16 autocast' if bf16 else ' in float32'} after a first AdamW"
                " update: weights, gradients, AdamW states, activations and the uint8 batch,"
                " without the allocator's rounding"
            ),
            "memory_micro_batch": micro_batch,
            "model_bytes": self.model_bytes,
            "optimizer_bytes": self.optimizer_bytes,
            "batch_bytes": self.batch_bytes,
        }

    @property
    def above_model_and_batch_bytes(self) -> int:
        """The peak less the weights and the batch: gradients, optimizer states, activations."""
        return self.peak_bytes - self.model_bytes - self.batch_bytes


def meta_model(variant: str, config: Any) -> torch.nn.Module:  # noqa: ANN401
    """``variant`` built on the meta device (shapes only; random initialisation skipped).

    (Building under fake tensors directly fails: timm's initialisers read values.)"""
    from show3d_kit.models.registry import build_model

    with torch.device("meta"):
        return build_model(variant, replace(config, weights=None))


def _module_bytes(model: torch.nn.Module) -> int:
    tensors = [*model.parameters(), *model.buffers()]
    return sum(
        t.untyped_storage().nbytes()
        for t in {t.untyped_storage()._cdata: t for t in tensors}.values()
    )


@contextmanager
def _fake_mode() -> Iterator[Any]:
    from torch._subclasses.fake_tensor import FakeTensorMode

    with FakeTensorMode(allow_non_fake_inputs=True) as mode:
        yield mode


def estimate_step(
    model: torch.nn.Module, micro_batch: int, *, bf16: bool, optimizer: bool = True
) -> StepEstimate:
    """The peak memory and FLOPs of training ``model`` (built by :func:`meta_model`; its
    parameters become fake) at ``micro_batch``, from fake tensors.

    The first step's AdamW update (every gradient, the states created), then the
    second step's forward and loss (under CPU bf16 autocast when ``bf16``) and backward,
    the optimizer's states held beside the activations; the second update holds what
    the first did and is not run. Without ``optimizer``: one forward + backward."""
    real = step_batch(model, micro_batch, torch.device("cpu"))
    with _fake_mode() as mode:
        fake = model.to_empty(device="cpu")  # fake CPU parameters, in place
        fake.train()
        batch = {k: mode.from_tensor(v) for k, v in real.items()}
        return _run_steps(fake, batch, bf16, optimizer)


def _run_steps(
    model: torch.nn.Module,
    batch: dict[str, torch.Tensor],
    bf16: bool,
    optimizer: bool,
) -> StepEstimate:
    """Forward, loss and backward (and AdamW) of ``model`` on ``batch`` under :class:`StepTracer`:
    the loop's second step, with the first step's update before it."""
    live = StepTracer()
    for tensor in [*model.parameters(), *model.buffers(), *batch.values()]:
        live.add(tensor)
    model_bytes = _module_bytes(model)
    batch_bytes = live.live_bytes - model_bytes
    # foreach: the implementation AdamW picks on a GPU (one kernel over all parameters)
    adamw = torch.optim.AdamW(model.parameters(), lr=1e-6, foreach=True) if optimizer else None
    with live:
        if adamw is not None:
            # the first step's update: every parameter's gradient, AdamW's states created
            # with the update's temporaries (the second step holds the states beside its
            # activations)
            for p in model.parameters():
                p.grad = torch.zeros_like(p)
            adamw.step()
            model.zero_grad(set_to_none=True)
        with torch.autocast(device_type="cpu", dtype=torch.bfloat16, enabled=bf16):
            outputs = model(batch)
            loss, _ = model.loss(batch, outputs)
        loss.float().backward()
        del outputs, loss
        # (this step's own update holds what the first one held: weights, gradients,
        # states and the update's temporaries, the activations freed; not run again)
    states = adamw.state.values() if adamw is not None else ()
    optimizer_bytes = sum(
        v.untyped_storage().nbytes()
        for state in states
        for v in state.values()
        if isinstance(v, torch.Tensor)
    )
    model.zero_grad(set_to_none=True)
    return StepEstimate(
        peak_bytes=live.peak_bytes,
        model_bytes=model_bytes,
        batch_bytes=batch_bytes,
        optimizer_bytes=optimizer_bytes,
        forward_flops=live.forward_flops,
        backward_flops=live.backward_flops,
    )


def step_batch(
    model: torch.nn.Module, batch_size: int, device: torch.device
) -> dict[str, torch.Tensor]:
    """A synthetic micro-batch of the batch contract for ``model``, its images uint8."""
    from show3d_kit.models.batch import synthetic_batch

    batch = synthetic_batch(
        batch_size,
        int(model.window),
        tuple(model.input_size_px),
        with_depth_prior=bool(getattr(model.config, "use_aux_candidate_logits", False)),
    )
    batch["images"] = (batch["images"] * 255.0).round().to(torch.uint8)  # as the loader sends
    return {k: v.to(device) for k, v in batch.items()}
