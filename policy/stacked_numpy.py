"""`stacked_model.forward_backward` in numpy on buffers allocated once: the stacked trainer's full-batch step.

At the paper preset's batch of 8 a stacked step is a few MFLOP spread over ~90 tensor ops,
so its cost is per-op overhead: torch eager's dispatch is ~5-10 us an op, a numpy ufunc or
small matmul on a preallocated `out=` buffer ~1-3 us. `NumpyStep` is the same training
forward and written-out backward as `forward_backward` (same parameter layout: im2col rows
k * C + c, dense weights in (time, channel) order; batch norm's statistics per model over its
own rows), with the activations laid out as (batch * steps, K * channels) (see `_Layer`).

It reads the stack's parameters and writes its gradients and running statistics through numpy
views of the stack's own tensors (`StackedCNN.flat`, `flat.grad`, `buffers`), so `FlatAdam`
(torch's fused kernel on the same memory) and everything else in the trainer is unchanged.
Only the CPU and one batch size: the trainer keeps `forward_backward` for an epoch's short last
batch and for other devices. tests/policy/test_stacked_step.py holds it to autograd on
separate `HandoverCNN`s, as `forward_backward`.
"""

from __future__ import annotations

import numpy as np

from policy.network_numpy import BN_EPS, CONV_FILTERS, KERNEL_SIZE
from policy.stacked_model import BN_MOMENTUM, StackedCNN


def _view(array: np.ndarray, shape: tuple[int, ...]) -> np.ndarray:
    """`array` in another shape, always a view (results written to it must reach the stack's tensors)."""
    view = array.reshape(shape)
    if not np.shares_memory(view, array):
        raise ValueError("not a view")
    return view


class _Layer:
    """One conv layer's parameter and gradient views and its buffers (allocated once).

    Activations are kept as (rows, K * channels): a per-channel operand is then one contiguous row
    of K * channels, which numpy broadcasts over the rows faster than (K, 1, channels) over
    (K, rows, channels), and a sum over every model's rows is one product instead of K.
    The convolution products still run per model, on (K, rows, C) strided views of that layout."""

    def __init__(self, step: NumpyStep, i: int, features: int, channels: int, stats: tuple):
        k, rows, batch, steps = step.models, step.rows, step.batch, step.steps
        width = k * channels
        p, g = step.p, step.g
        self.weight = p[f"conv{i}.weight"]  # (K, 3 C_in, C)
        self.weight_t = self.weight.transpose(0, 2, 1)
        self.bias, self.g_bias = _view(p[f"conv{i}.bias"], (1, width)), _view(g[f"conv{i}.bias"], (1, width))
        self.gamma, self.g_gamma = (
            _view(p[f"bn{i}.weight"], (1, width)),
            _view(g[f"bn{i}.weight"], (1, width)),
        )
        self.beta, self.g_beta = _view(p[f"bn{i}.bias"], (1, width)), _view(g[f"bn{i}.bias"], (1, width))
        self.g_weight = g[f"conv{i}.weight"]
        self.cols = np.zeros((k, batch, steps, KERNEL_SIZE, features), np.float32)  # zero borders
        self.cols_rows = self.cols.reshape(k, rows, KERNEL_SIZE * features)
        self.cols_t = self.cols_rows.transpose(0, 2, 1)
        self.a = np.empty((rows, width), np.float32)  # ReLU output = batch-norm input
        self.centred = np.empty_like(self.a)  # a - mean
        self.out = np.empty_like(self.a)  # the output; in the backward, the gradient arriving at it
        self.tmp = np.empty_like(self.a)

        def per_model(a: np.ndarray) -> np.ndarray:  # (K, rows, C) view of a (rows, K * C) buffer
            return a.reshape(rows, k, channels).transpose(1, 0, 2)

        self.a_k, self.tmp_k = per_model(self.a), per_model(self.tmp)
        self.out_k4 = self.out.reshape(batch, steps, k, channels).transpose(
            2, 0, 1, 3
        )  # (K, batch, steps, C)
        self.mean, self.var = stats  # (1, K * C) views of the step's packed statistics
        self.invstd, self.scale = np.empty((1, width), np.float32), np.empty((1, width), np.float32)
        self.coef, self.g_mean = np.empty_like(self.invstd), np.empty_like(self.invstd)  # backward's
        self.g_cols = np.empty((k, rows, KERNEL_SIZE * features), np.float32)
        self.taps = self.g_cols.reshape(k, batch, steps, KERNEL_SIZE, features)


class NumpyStep:
    """One training step's forward and backward of `stack` on (K, batch, window, 100) normalised windows."""

    def __init__(self, stack: StackedCNN, batch: int):
        if stack.flat.device.type != "cpu":
            raise ValueError("NumpyStep runs on the CPU only")
        self.models, self.batch, self.steps = stack.size, batch, stack.window
        self.rows = rows = batch * self.steps
        k = self.models
        self.p = {n: v.numpy() for n, v in stack.params.items()}  # views: Adam's updates show here
        self.g = {n: v.numpy() for n, v in stack.grads.items()}
        # Running statistics of all layers, packed as the stack packs them (StackedCNN.running).
        self.running_mean = stack.running["running_mean"].numpy()
        self.running_var = stack.running["running_var"].numpy()
        self.means, self.vars = np.empty_like(self.running_mean), np.empty_like(self.running_var)
        self.scratch = np.empty_like(self.running_mean)
        self.layers: list[_Layer] = []
        features, offset = self.p["conv0.weight"].shape[1] // KERNEL_SIZE, 0
        for i, channels in enumerate(CONV_FILTERS):
            n = k * channels
            stats = tuple(a[offset : offset + n].reshape(1, n) for a in (self.means, self.vars))
            self.layers.append(_Layer(self, i, features, channels, stats))
            features, offset = channels, offset + n
        self.logit_mask = stack.buffers["logit_mask"].numpy()
        self.dense_in = np.empty((k, batch, self.steps * CONV_FILTERS[-1]), np.float32)
        self.dense_in4 = self.dense_in.reshape(k, batch, self.steps, CONV_FILTERS[-1])
        self.hd = np.empty((k, batch, self.p["dense.bias"].shape[2]), np.float32)
        self.logits = np.empty((k, batch, self.p["out.bias"].shape[2]), np.float32)
        self.g_h = np.empty_like(self.dense_in)
        self.g_h4 = self.g_h.reshape(self.dense_in4.shape)
        self.g_hd = np.empty_like(self.hd)
        # Sums and means over the rows as (1, rows) @ (rows, K * C) products.
        self.ones_rows = np.ones((1, rows), np.float32)
        self.mean_rows = np.full((1, rows), 1 / rows, np.float32)
        self.ones_batch = np.ones((k, 1, batch), np.float32)
        self.inv_rows = np.float32(1 / rows)
        self.var_weight = BN_MOMENTUM * rows / (rows - 1)  # the running variance is the unbiased one
        self.flat_label = (np.arange(k * batch) * self.logits.shape[2]).reshape(k, batch)

    def __call__(self, x: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """Gradients of the sum of the per-model mean cross-entropies into the stack's `flat.grad`;
        running statistics updated. Returns the (K,) losses."""
        matmul, multiply = np.matmul, np.multiply
        h = x
        for layer in self.layers:
            cols = layer.cols
            cols[:, :, 1:, 0] = h[:, :, :-1]
            cols[:, :, :, 1] = h
            cols[:, :, :-1, 2] = h[:, :, 1:]
            a, centred, invstd = layer.a, layer.centred, layer.invstd
            matmul(layer.cols_rows, layer.weight, out=layer.a_k)
            a += layer.bias
            np.maximum(a, 0, out=a)
            # Batch norm (training): (a - mean) * invstd * gamma + beta, the biased variance.
            matmul(self.mean_rows, a, out=layer.mean)
            np.subtract(a, layer.mean, out=centred)
            multiply(centred, centred, out=layer.tmp)
            matmul(self.mean_rows, layer.tmp, out=layer.var)
            np.add(layer.var, BN_EPS, out=invstd)
            np.sqrt(invstd, out=invstd)
            np.divide(1, invstd, out=invstd)
            multiply(invstd, layer.gamma, out=layer.scale)
            multiply(centred, layer.scale, out=layer.out)
            layer.out += layer.beta
            h = layer.out_k4
        self.running_mean *= 1 - BN_MOMENTUM
        multiply(self.means, BN_MOMENTUM, out=self.scratch)
        self.running_mean += self.scratch
        self.running_var *= 1 - BN_MOMENTUM
        multiply(self.vars, self.var_weight, out=self.scratch)
        self.running_var += self.scratch
        p, g = self.p, self.g
        self.dense_in4[...] = h  # (time, channel) order, as the stacked dense weights
        h = self.dense_in
        hd, logits = self.hd, self.logits
        matmul(h, p["dense.weight"], out=hd)
        hd += p["dense.bias"]
        np.maximum(hd, 0, out=hd)
        matmul(hd, p["out.weight"], out=logits)
        logits += p["out.bias"]
        logits += self.logit_mask
        # Cross-entropy and its gradient (softmax - one-hot) / batch; a padded class (-inf) gets 0.
        logits -= logits.max(axis=2, keepdims=True)
        flat = logits.reshape(-1)
        at_label = self.flat_label + labels
        picked = flat[at_label]
        np.exp(logits, out=logits)
        total = logits.sum(axis=2, keepdims=True)
        losses = (np.log(total[:, :, 0]) - picked).mean(axis=1)
        logits /= total * self.batch
        flat[at_label] -= 1 / self.batch
        go = logits
        matmul(hd.transpose(0, 2, 1), go, out=g["out.weight"])
        matmul(self.ones_batch, go, out=g["out.bias"])
        g_hd = self.g_hd
        matmul(go, p["out.weight"].transpose(0, 2, 1), out=g_hd)
        g_hd *= hd > 0
        matmul(h.transpose(0, 2, 1), g_hd, out=g["dense.weight"])
        matmul(self.ones_batch, g_hd, out=g["dense.bias"])
        matmul(g_hd, p["dense.weight"].transpose(0, 2, 1), out=self.g_h)
        self.layers[-1].out_k4[...] = self.g_h4  # the last layer's output is not needed any more
        for i in range(len(self.layers) - 1, -1, -1):
            layer = self.layers[i]
            grad, tmp, invstd = layer.out, layer.tmp, layer.invstd
            # Batch norm's training backward: gamma * invstd * (g - mean(g) - xhat * mean(g * xhat)),
            # xhat = centred * invstd; d gamma = sum(g * xhat), d beta = sum(g).
            matmul(self.ones_rows, grad, out=layer.g_beta)
            multiply(grad, layer.centred, out=tmp)
            matmul(self.ones_rows, tmp, out=layer.g_gamma)
            layer.g_gamma *= invstd
            multiply(invstd, layer.g_gamma, out=layer.coef)
            layer.coef *= self.inv_rows
            multiply(layer.g_beta, self.inv_rows, out=layer.g_mean)
            multiply(layer.centred, layer.coef, out=tmp)
            np.subtract(grad, tmp, out=tmp)
            tmp -= layer.g_mean
            tmp *= layer.scale
            tmp *= layer.a > 0  # ReLU's backward
            matmul(layer.cols_t, layer.tmp_k, out=layer.g_weight)
            matmul(self.ones_rows, tmp, out=layer.g_bias)
            if i == 0:
                break  # no gradient for the input
            matmul(layer.tmp_k, layer.weight_t, out=layer.g_cols)
            taps = layer.taps
            # The layer below's output is not needed any more: it takes its gradient (im2col's backward:
            # window step t of tap k came from step t + k - 1 of the layer below).
            below = self.layers[i - 1].out_k4
            below[...] = taps[:, :, :, 1]
            below[:, :, :-1] += taps[:, :, 1:, 0]
            below[:, :, 1:] += taps[:, :, :-1, 2]
        return losses
