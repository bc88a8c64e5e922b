"""K independent `HandoverCNN`s evaluated as one network: every tensor gets a leading model axis.

At batch 8 a `HandoverCNN` training step costs ~3 ms on a CPU, nearly all of it
torch's per-op dispatch (the matrices are tiny). Stacking K models turns each
layer of each model into one batched op (`torch.baddbmm` over the model axis),
so a step of K models costs little more than a step of one. The maths per model
is unchanged:

- convolution: the same im2col product as `HandoverCNN.forward`, per model;
- batch norm: activations laid out as (rows, K * channels), so torch's own
  batch-norm kernel takes each model's statistics over that model's batch only,
  with the same momentum and eps as `nn.BatchNorm1d(eps=BN_EPS)`;
- output: padded to the largest class count; a padded logit is -inf, which
  gives the same softmax and loss and an exactly-zero gradient to its weights
  (so Adam leaves them at their initial value).

`StackedCNN.from_models` / `.model(row, ...)` convert to and from ordinary
`HandoverCNN`s, so evaluation, reports and bundles do not know about stacking.

Training does not use autograd: `forward_backward` is the same forward with the
backward pass written out (the gradients autograd would compute, layer by layer,
with torch's own batch-norm backward kernel), ~90 tensor ops per step instead of
autograd's ~300 nodes plus their bookkeeping, which at batch 8 was most of a step.
tests/policy/test_stacked_step.py checks it against autograd on `HandoverCNN`.
"""

from __future__ import annotations

from collections.abc import Sequence

import torch
from torch import nn

from policy.model import BN_EPS, CONV_FILTERS, KERNEL_SIZE, HandoverCNN

BN_MOMENTUM = 0.1  # nn.BatchNorm1d's default, which HandoverCNN uses


class StackedCNN:
    """Parameters (tensors with a leading model axis) and batch-norm buffers of K models.

    All parameters are views into one flat tensor (`flat`), and their gradients views into
    `flat.grad`: Adam then updates the whole stack in a handful of ops instead of a loop over
    ~30 tensors (at this size the loop alone cost ~2 ms per step). Elementwise, it is the same
    update. Parameter tensors are stored parameter-major, each one contiguous (K, ...).
    """

    def __init__(
        self,
        params: dict[str, torch.Tensor],
        buffers: dict[str, torch.Tensor],
        num_classes: list[int],
        window: int,
    ):
        device = next(iter(params.values())).device
        total = sum(v.numel() for v in params.values())
        self.flat = torch.empty(total, device=device, requires_grad=True)
        self.flat.grad = torch.zeros(total, device=device)
        self.params: dict[str, torch.Tensor] = {}
        self.grads: dict[str, torch.Tensor] = {}  # views of flat.grad, in the parameters' shapes
        offset = 0
        with torch.no_grad():
            for name, value in params.items():
                n = value.numel()
                self.flat[offset : offset + n] = value.reshape(-1)
                self.params[name] = self.flat.detach()[offset : offset + n].view(value.shape)
                self.grads[name] = self.flat.grad[offset : offset + n].view(value.shape)
                offset += n
        self.buffers, self.num_classes, self.window = buffers, num_classes, window
        # Each kind of batch-norm running statistic of all layers in one flat tensor (the buffers are
        # views of it, layer after layer), so a numpy step updates them in one op (policy.stacked_numpy).
        self.running = {kind: _pack(buffers, kind) for kind in ("running_mean", "running_var")}

    @property
    def size(self) -> int:
        return len(self.num_classes)

    def parameters(self) -> list[torch.Tensor]:
        return [self.flat]

    def zero_grad(self) -> None:
        self.flat.grad.zero_()

    def relayout(self, flat: torch.Tensor, rows: torch.Tensor) -> torch.Tensor:
        """A flat tensor in this stack's layout (e.g. an Adam moment) reduced to `rows`, in the layout of `select(rows)`."""
        parts, offset = [], 0
        for value in self.params.values():
            n = value.numel()
            parts.append(flat[offset : offset + n].view(value.shape)[rows].reshape(-1))
            offset += n
        return torch.cat(parts)

    @classmethod
    def from_models(cls, models: Sequence[HandoverCNN], device: torch.device) -> StackedCNN:
        window = models[0].window
        if any(m.window != window for m in models):
            raise ValueError("all stacked models must have the same window")
        width = max(m.num_classes for m in models)
        per_model = [_stackable(m, width) for m in models]
        params = {k: torch.stack([p[k] for p, _ in per_model]).to(device) for k in per_model[0][0]}
        buffers = {k: torch.stack([b[k] for _, b in per_model]).to(device) for k in per_model[0][1]}
        return cls(params, buffers, [m.num_classes for m in models], window)

    def select(self, rows: Sequence[int]) -> StackedCNN:
        """A new stack of the given rows (a new flat tensor; see `FlatAdam.select`)."""
        index = torch.as_tensor(list(rows), dtype=torch.long, device=self.flat.device)
        params = {k: v.detach()[index] for k, v in self.params.items()}
        buffers = {k: v[index].clone() for k, v in self.buffers.items()}
        return StackedCNN(params, buffers, [self.num_classes[r] for r in rows], self.window)

    def gathered(self, rows: torch.Tensor) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        """Some rows' parameters and buffers (copies), for a step of a sub-stack."""
        return {k: v[rows] for k, v in self.params.items()}, {
            k: v[rows].clone() for k, v in self.buffers.items()
        }

    def row_view(self, row: int) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
        return {k: v[row : row + 1] for k, v in self.params.items()}, {
            k: v[row : row + 1] for k, v in self.buffers.items()
        }

    def snapshot(self, row: int) -> dict[str, torch.Tensor]:
        return {k: v[row].detach().clone() for k, v in (*self.params.items(), *self.buffers.items())}

    def model(self, row: int, snapshot: dict[str, torch.Tensor] | None = None, steps: int = 0) -> HandoverCNN:
        """Row `row` (or a snapshot of it) as an eval-mode `HandoverCNN` on the CPU."""
        values = {k: v.cpu() for k, v in (snapshot or self.snapshot(row)).items()}
        return _unstacked(values, self.num_classes[row], self.window, steps)


def forward(
    params: dict[str, torch.Tensor], buffers: dict[str, torch.Tensor], x: torch.Tensor, training: bool
) -> torch.Tensor:
    """(K, batch, window, 100) windows -> (K, batch, classes) logits; training mode updates `buffers`' running stats."""
    models, batch, steps = x.shape[0], x.shape[1], x.shape[2]
    h = (x - buffers["input_mean"]) / buffers["input_std"]
    for i, channels in enumerate(CONV_FILTERS):
        padded = nn.functional.pad(h, (0, 0, 1, 1))
        cols = torch.cat([padded[:, :, k : k + steps] for k in range(KERNEL_SIZE)], dim=3)
        h = torch.relu(
            torch.baddbmm(
                params[f"conv{i}.bias"], cols.reshape(models, batch * steps, -1), params[f"conv{i}.weight"]
            )
        )
        # (rows, K * channels): torch's batch norm then keeps every model's statistics to its own batch.
        flat = h.transpose(0, 1).reshape(batch * steps, models * channels)
        gamma, beta, running_mean, running_var = _batch_norm_tensors(params, buffers, i)
        flat = nn.functional.batch_norm(
            flat, running_mean, running_var, gamma, beta, training, BN_MOMENTUM, BN_EPS
        )
        h = (
            flat.view(batch * steps, models, channels)
            .transpose(0, 1)
            .reshape(models, batch, steps * channels)
        )
        if i + 1 < len(CONV_FILTERS):
            h = h.view(models, batch, steps, channels)
    # h is flattened in (time, channel) order; the stacked dense weights are stored in that order.
    h = torch.relu(torch.baddbmm(params["dense.bias"], h, params["dense.weight"]))
    return torch.baddbmm(params["out.bias"], h, params["out.weight"]) + buffers["logit_mask"]


def forward_backward(
    params: dict[str, torch.Tensor],
    buffers: dict[str, torch.Tensor],
    x: torch.Tensor,
    labels: torch.Tensor,
    grad_out: torch.Tensor | None = None,
    workspace: dict | None = None,
    normalised: bool = False,
) -> tuple[torch.Tensor, list[torch.Tensor]]:
    """One training forward of (K, batch, window, 100) windows and its backward, without autograd.

    Returns the (K,) `per_model_loss` and the gradients of its sum, one per parameter in `params`' order
    (what `per_model_loss(forward(...)).sum().backward()` gives). `grad_out`, if given, is a flat
    tensor in the stack's layout (`StackedCNN.flat.grad`) that receives them in one copy. Running
    batch-norm statistics in `buffers` are updated as the training forward updates them. `workspace`
    (a dict kept by the caller between steps) keeps the im2col buffers, whose zero padding never changes.
    `normalised`: `x` is already `(x - input_mean) / input_std` (the trainer normalises its windows once).
    """
    with torch.no_grad():
        models, batch, steps = x.shape[0], x.shape[1], x.shape[2]
        rows = batch * steps
        h = x if normalised else (x - buffers["input_mean"]) / buffers["input_std"]
        saved = []  # per conv layer: im2col input, ReLU output (BN input, flat layout), BN saved stats
        for i, channels in enumerate(CONV_FILTERS):
            cols = _im2col(h, workspace, i)
            a = torch.relu(torch.baddbmm(params[f"conv{i}.bias"], cols, params[f"conv{i}.weight"]))
            a_flat = a.transpose(0, 1).reshape(rows, models * channels)
            out, mean, invstd = torch.ops.aten.native_batch_norm(
                a_flat, *_batch_norm_tensors(params, buffers, i), True, BN_MOMENTUM, BN_EPS
            )
            saved.append((cols, a_flat, mean, invstd))
            h = out.view(rows, models, channels).transpose(0, 1).reshape(models, batch, steps, channels)
        h = h.reshape(models, batch, -1)  # (time, channel) order, as the stacked dense weights
        hd = torch.relu(torch.baddbmm(params["dense.bias"], h, params["dense.weight"]))
        logits = torch.baddbmm(params["out.bias"], hd, params["out.weight"]) + buffers["logit_mask"]
        losses = per_model_loss(logits, labels)
        # d(sum of per-model mean cross-entropies)/d logits = (softmax - one-hot) / batch (0 at a padded class)
        g = torch.softmax(logits, dim=2)
        g.scatter_add_(2, labels.unsqueeze(2), torch.full_like(labels, -1, dtype=g.dtype).unsqueeze(2))
        g.div_(batch)
        grads: dict[str, torch.Tensor] = {
            "out.weight": torch.bmm(hd.transpose(1, 2), g),
            "out.bias": g.sum(1, keepdim=True),
        }
        g = torch.ops.aten.threshold_backward(torch.bmm(g, params["out.weight"].transpose(1, 2)), hd, 0)
        grads["dense.weight"] = torch.bmm(h.transpose(1, 2), g)
        grads["dense.bias"] = g.sum(1, keepdim=True)
        g = torch.bmm(g, params["dense.weight"].transpose(1, 2))  # (K, batch, window * channels)
        for i in reversed(range(len(CONV_FILTERS))):
            cols, a_flat, mean, invstd = saved[i]
            channels = CONV_FILTERS[i]
            g_flat = g.reshape(models, rows, channels).transpose(0, 1).reshape(rows, models * channels)
            gamma, _, running_mean, running_var = _batch_norm_tensors(params, buffers, i)
            g_a, g_gamma, g_beta = torch.ops.aten.native_batch_norm_backward(
                g_flat, a_flat, gamma, running_mean, running_var, mean, invstd, True, BN_EPS, [True] * 3
            )
            grads[f"bn{i}.weight"] = g_gamma.view(models, channels)
            grads[f"bn{i}.bias"] = g_beta.view(models, channels)
            g_z = (
                torch.ops.aten.threshold_backward(g_a, a_flat, 0).view(rows, models, channels).transpose(0, 1)
            )
            grads[f"conv{i}.weight"] = torch.bmm(cols.transpose(1, 2), g_z)
            grads[f"conv{i}.bias"] = g_z.sum(1, keepdim=True)
            if i == 0:
                break  # no gradient for the input
            # im2col's backward: window step t of tap k came from step t + k - 1 of the layer below.
            g_cols = torch.bmm(g_z, params[f"conv{i}.weight"].transpose(1, 2)).view(
                models, batch, steps, KERNEL_SIZE, -1
            )
            g = g_cols[:, :, :, 1].clone()
            g[:, :, :-1] += g_cols[:, :, 1:, 0]
            g[:, :, 1:] += g_cols[:, :, :-1, 2]
        ordered = [grads[name].reshape(params[name].shape) for name in params]
        if grad_out is not None:
            torch.cat([v.reshape(-1) for v in ordered], out=grad_out)
    return losses, ordered


def _batch_norm_tensors(params: dict, buffers: dict, layer: int) -> tuple[torch.Tensor, ...]:
    """Weight, bias, running mean and variance of a batch-norm layer as (K * channels,) views."""
    return (
        params[f"bn{layer}.weight"].reshape(-1),
        params[f"bn{layer}.bias"].reshape(-1),
        buffers[f"bn{layer}.running_mean"].view(-1),
        buffers[f"bn{layer}.running_var"].view(-1),
    )


def _im2col(h: torch.Tensor, workspace: dict | None, layer: int) -> torch.Tensor:
    """(K, batch, steps, C) -> (K, batch * steps, 3 C): `forward`'s padded im2col (tap k of step t is step
    t + k - 1, zero outside), written into a buffer whose zero borders are set once."""
    models, batch, steps, channels = h.shape
    key = (layer, *h.shape)
    cols = None if workspace is None else workspace.get(key)
    if cols is None:
        cols = h.new_zeros(models, batch, steps, KERNEL_SIZE, channels)
        if workspace is not None:
            workspace[key] = cols
    cols[:, :, 1:, 0] = h[:, :, :-1]
    cols[:, :, :, 1] = h
    cols[:, :, :-1, 2] = h[:, :, 1:]
    return cols.view(models, batch * steps, KERNEL_SIZE * channels)


def per_model_loss(logits: torch.Tensor, labels: torch.Tensor) -> torch.Tensor:
    """(K,) mean cross-entropy of each model over its own batch (what nn.CrossEntropyLoss gives one model)."""
    models, batch, width = logits.shape
    losses = nn.functional.cross_entropy(
        logits.reshape(models * batch, width), labels.reshape(-1), reduction="none"
    )
    return losses.view(models, batch).mean(dim=1)


class FlatAdam:
    """`torch.optim.Adam(fused=True)`'s update (default betas and eps, no weight decay) of a stack's flat
    tensor, calling the fused kernel directly: the optimiser's Python wrapper around the one kernel
    cost more than the kernel at this size. Adam is elementwise, so every row updates as its fit
    would alone."""

    BETAS, EPS = (0.9, 0.999), 1e-8

    def __init__(self, stack: StackedCNN, lr: float):
        self.stack, self.lr = stack, lr
        self.exp_avg = torch.zeros_like(stack.flat.detach())
        self.exp_avg_sq = torch.zeros_like(stack.flat.detach())
        self.steps = torch.zeros((), dtype=torch.float32)  # shared: every fit takes every step

    def step(self) -> None:
        self.steps.add_(1)
        torch._fused_adam_(
            [self.stack.flat.detach()],
            [self.stack.flat.grad],
            [self.exp_avg],
            [self.exp_avg_sq],
            [],
            [self.steps],
            amsgrad=False,
            lr=self.lr,
            beta1=self.BETAS[0],
            beta2=self.BETAS[1],
            weight_decay=0.0,
            eps=self.EPS,
            maximize=False,
        )

    def select(self, rows: Sequence[int], new_stack: StackedCNN) -> FlatAdam:
        """This optimiser's state for `new_stack = self.stack.select(rows)`: the kept rows' moments."""
        index = torch.as_tensor(list(rows), dtype=torch.long, device=self.exp_avg.device)
        new = FlatAdam(new_stack, self.lr)
        new.exp_avg = self.stack.relayout(self.exp_avg, index)
        new.exp_avg_sq = self.stack.relayout(self.exp_avg_sq, index)
        new.steps = self.steps.clone()
        return new


def _pack(buffers: dict[str, torch.Tensor], kind: str) -> torch.Tensor:
    """`bn{i}.<kind>` of every layer copied into one flat tensor; `buffers` then holds views of it."""
    names = [f"bn{i}.{kind}" for i in range(len(CONV_FILTERS))]
    packed = torch.cat([buffers[name].reshape(-1) for name in names])
    offset = 0
    for name in names:
        shape, n = buffers[name].shape, buffers[name].numel()
        buffers[name] = packed[offset : offset + n].view(shape)
        offset += n
    return packed


def _stackable(model: HandoverCNN, width: int) -> tuple[dict[str, torch.Tensor], dict[str, torch.Tensor]]:
    """One model's tensors in the stacked layout (before stacking)."""
    state = {k: v.detach().float() for k, v in model.state_dict().items()}
    params: dict[str, torch.Tensor] = {}
    buffers: dict[str, torch.Tensor] = {
        "input_mean": state["input_mean"].view(1, 1, -1),
        "input_std": state["input_std"].view(1, 1, -1),
    }
    for i in range(len(CONV_FILTERS)):
        conv, bn = f"convs.{3 * i}", f"convs.{3 * i + 2}"
        w = state[
            f"{conv}.weight"
        ]  # (out, in, k) -> (k * in, out): row k*in + c, as HandoverCNN.forward's im2col
        params[f"conv{i}.weight"] = w.permute(2, 1, 0).reshape(-1, w.shape[0]).clone()
        params[f"conv{i}.bias"] = state[f"{conv}.bias"].view(1, -1).clone()
        params[f"bn{i}.weight"] = state[f"{bn}.weight"].clone()
        params[f"bn{i}.bias"] = state[f"{bn}.bias"].clone()
        buffers[f"bn{i}.running_mean"] = state[f"{bn}.running_mean"].clone()
        buffers[f"bn{i}.running_var"] = state[f"{bn}.running_var"].clone()
    dense = state["dense.weight"]  # (8, channels * window) in (channel, time) order -> (window * channels, 8)
    channels = CONV_FILTERS[-1]
    params["dense.weight"] = (
        dense.view(-1, channels, model.window).permute(2, 1, 0).reshape(-1, dense.shape[0]).clone()
    )
    params["dense.bias"] = state["dense.bias"].view(1, -1).clone()
    pad = width - model.num_classes
    params["out.weight"] = nn.functional.pad(state["out.weight"].t(), (0, pad)).contiguous()
    params["out.bias"] = nn.functional.pad(state["out.bias"], (0, pad)).view(1, -1)
    mask = torch.zeros(1, width)
    mask[0, model.num_classes :] = float("-inf")
    buffers["logit_mask"] = mask
    return params, buffers


def _unstacked(values: dict[str, torch.Tensor], num_classes: int, window: int, steps: int) -> HandoverCNN:
    model = HandoverCNN(num_classes, window)
    state: dict[str, torch.Tensor] = {
        "input_mean": values["input_mean"].reshape(-1),
        "input_std": values["input_std"].reshape(-1),
    }
    in_channels = model.features
    for i, out_channels in enumerate(CONV_FILTERS):
        conv, bn = f"convs.{3 * i}", f"convs.{3 * i + 2}"
        w = values[f"conv{i}.weight"].reshape(KERNEL_SIZE, in_channels, out_channels)
        state[f"{conv}.weight"] = w.permute(2, 1, 0).contiguous()
        state[f"{conv}.bias"] = values[f"conv{i}.bias"].reshape(-1)
        state[f"{bn}.weight"], state[f"{bn}.bias"] = values[f"bn{i}.weight"], values[f"bn{i}.bias"]
        state[f"{bn}.running_mean"], state[f"{bn}.running_var"] = (
            values[f"bn{i}.running_mean"],
            values[f"bn{i}.running_var"],
        )
        state[f"{bn}.num_batches_tracked"] = torch.tensor(steps, dtype=torch.long)
        in_channels = out_channels
    dense = values["dense.weight"]  # (window * channels, 8)
    state["dense.weight"] = (
        dense.view(window, in_channels, -1).permute(2, 1, 0).reshape(dense.shape[1], -1).contiguous()
    )
    state["dense.bias"] = values["dense.bias"].reshape(-1)
    state["out.weight"] = values["out.weight"][:, :num_classes].t().contiguous()
    state["out.bias"] = values["out.bias"].reshape(-1)[:num_classes]
    model.load_state_dict(state)
    return model.eval()
