"""`stacked_model.forward_backward` in numpy on buffers allocated once: the stacked trainer's full-batch step.

At the paper preset's batch of 8 a stacked step is a few MFLOP spread over ~90 tensor ops,
so its cost is per-op overhead: torch eager's dispatch is ~5-10 us an op, a numpy ufunc or
small matmul on a preallocated `out=` buffer ~1-3 us. `NumpyStep` is the same training
forward and written-out backward as `forward_backward` (same layout: (K, batch * steps,
channels) activations, im2col rows k * C + c, dense weights in (time, channel) order), with
batch norm's statistics taken per model over its own rows along axis 1.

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


class NumpyStep:
    """One training step's forward and backward of `stack` on (K, batch, window, 100) normalised windows."""

    def __init__(self, stack: StackedCNN, batch: int):
        if stack.flat.device.type != "cpu":
            raise ValueError("NumpyStep runs on the CPU only")
        self.models, self.batch, self.steps = stack.size, batch, stack.window
        self.p = {k: v.numpy() for k, v in stack.params.items()}  # views: Adam's updates show here
        self.g = {k: v.numpy() for k, v in stack.grads.items()}
        self.b = {k: v.numpy() for k, v in stack.buffers.items()}
        self.width = self.p["out.bias"].shape[2]
        k, rows = self.models, batch * self.steps
        features = self.p["conv0.weight"].shape[1] // KERNEL_SIZE
        self.layers = []
        for channels in CONV_FILTERS:
            f32 = np.float32
            self.layers.append(
                {
                    "cols": np.zeros((k, batch, self.steps, KERNEL_SIZE, features), f32),  # zero borders
                    "a": np.empty((k, rows, channels), f32),  # ReLU output = batch-norm input
                    "xhat": np.empty((k, rows, channels), f32),
                    "out": np.empty((k, rows, channels), f32),
                    "tmp": np.empty((k, rows, channels), f32),
                    "mean": np.empty((k, 1, channels), f32),
                    "var": np.empty((k, 1, channels), f32),
                    "invstd": np.empty((k, 1, channels), f32),
                    "g_cols": np.empty((k, rows, KERNEL_SIZE * features), f32),
                }
            )
            features = channels
        self.rows = rows
        self.hd = np.empty((k, batch, self.p["dense.bias"].shape[2]), np.float32)
        self.logits = np.empty((k, batch, self.width), np.float32)
        self.g_h = np.empty((k, batch, self.steps * CONV_FILTERS[-1]), np.float32)
        self.g_hd = np.empty_like(self.hd)
        # Sums and means over a model's rows as (K, 1, n) @ (K, n, C) products: a reduction over the
        # middle axis costs numpy ~8 us at these sizes, the product ~2 us.
        self.ones_rows = np.ones((k, 1, rows), np.float32)
        self.mean_rows = np.full((k, 1, rows), 1 / rows, np.float32)
        self.ones_batch = np.ones((k, 1, batch), np.float32)
        self.unbias = rows / (rows - 1)  # batch norm's running variance is the unbiased one
        self.picked = (np.arange(k)[:, None], np.arange(batch)[None, :])

    def __call__(self, x: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """Gradients of the sum of the per-model mean cross-entropies into the stack's `flat.grad`;
        running statistics updated. Returns the (K,) losses."""
        p, g, b = self.p, self.g, self.b
        h = x
        for i, layer in enumerate(self.layers):
            cols = layer["cols"]
            cols[:, :, 1:, 0] = h[:, :, :-1]
            cols[:, :, :, 1] = h
            cols[:, :, :-1, 2] = h[:, :, 1:]
            a = layer["a"]
            np.matmul(cols.reshape(self.models, self.rows, -1), p[f"conv{i}.weight"], out=a)
            a += p[f"conv{i}.bias"]
            np.maximum(a, 0, out=a)
            mean, var, invstd, xhat, tmp = (layer[n] for n in ("mean", "var", "invstd", "xhat", "tmp"))
            np.matmul(self.mean_rows, a, out=mean)
            np.subtract(a, mean, out=xhat)
            np.multiply(xhat, xhat, out=tmp)
            np.matmul(self.mean_rows, tmp, out=var)  # biased, as batch norm normalises with
            np.add(var, BN_EPS, out=invstd)
            np.sqrt(invstd, out=invstd)
            np.divide(1, invstd, out=invstd)
            xhat *= invstd
            out = layer["out"]
            np.multiply(xhat, p[f"bn{i}.weight"][:, None], out=out)
            out += p[f"bn{i}.bias"][:, None]
            running_mean, running_var = b[f"bn{i}.running_mean"], b[f"bn{i}.running_var"]
            running_mean *= 1 - BN_MOMENTUM
            running_mean += BN_MOMENTUM * mean[:, 0]
            running_var *= 1 - BN_MOMENTUM
            running_var += (BN_MOMENTUM * self.unbias) * var[:, 0]
            h = out.reshape(self.models, self.batch, self.steps, -1)
        h = h.reshape(self.models, self.batch, -1)  # (time, channel) order, as the stacked dense weights
        hd, logits = self.hd, self.logits
        np.matmul(h, p["dense.weight"], out=hd)
        hd += p["dense.bias"]
        np.maximum(hd, 0, out=hd)
        np.matmul(hd, p["out.weight"], out=logits)
        logits += p["out.bias"]
        logits += b["logit_mask"]
        # Cross-entropy and its gradient (softmax - one-hot) / batch; a padded class (-inf) gets 0.
        logits -= logits.max(axis=2, keepdims=True)
        picked = logits[self.picked[0], self.picked[1], labels]
        np.exp(logits, out=logits)
        total = logits.sum(axis=2, keepdims=True)
        losses = (np.log(total[:, :, 0]) - picked).mean(axis=1)
        logits /= total * self.batch
        go = logits
        go[self.picked[0], self.picked[1], labels] -= 1 / self.batch
        np.matmul(hd.transpose(0, 2, 1), go, out=g["out.weight"])
        np.matmul(self.ones_batch, go, out=g["out.bias"])
        g_hd = self.g_hd
        np.matmul(go, p["out.weight"].transpose(0, 2, 1), out=g_hd)
        g_hd *= hd > 0
        np.matmul(h.transpose(0, 2, 1), g_hd, out=g["dense.weight"])
        np.matmul(self.ones_batch, g_hd, out=g["dense.bias"])
        np.matmul(g_hd, p["dense.weight"].transpose(0, 2, 1), out=self.g_h)
        grad = self.g_h.reshape(self.models, self.rows, -1)
        for i in reversed(range(len(self.layers))):
            layer = self.layers[i]
            a, xhat, invstd, tmp = layer["a"], layer["xhat"], layer["invstd"], layer["tmp"]
            g_beta, g_gamma = g[f"bn{i}.bias"][:, None], g[f"bn{i}.weight"][:, None]  # (K, 1, C) views
            np.matmul(self.ones_rows, grad, out=g_beta)
            np.multiply(grad, xhat, out=tmp)
            np.matmul(self.ones_rows, tmp, out=g_gamma)
            # Batch norm's training backward: gamma * invstd * (g - mean(g) - xhat * mean(g * xhat)).
            np.multiply(xhat, g_gamma / self.rows, out=tmp)
            np.subtract(grad, tmp, out=tmp)
            tmp -= g_beta / self.rows
            tmp *= invstd * p[f"bn{i}.weight"][:, None]
            tmp *= a > 0  # ReLU's backward
            cols = layer["cols"].reshape(self.models, self.rows, -1)
            np.matmul(cols.transpose(0, 2, 1), tmp, out=g[f"conv{i}.weight"])
            np.matmul(self.ones_rows, tmp, out=g[f"conv{i}.bias"])
            if i == 0:
                break  # no gradient for the input
            g_cols = layer["g_cols"]
            np.matmul(tmp, p[f"conv{i}.weight"].transpose(0, 2, 1), out=g_cols)
            taps = g_cols.reshape(self.models, self.batch, self.steps, KERNEL_SIZE, -1)
            below = self.layers[i - 1]["out"].reshape(self.models, self.batch, self.steps, -1)
            grad4 = below  # the layer below's output is not needed any more: reuse it for its gradient
            grad4[...] = taps[:, :, :, 1]
            grad4[:, :, :-1] += taps[:, :, 1:, 0]
            grad4[:, :, 1:] += taps[:, :, :-1, 2]
            grad = grad4.reshape(self.models, self.rows, -1)
        return losses
