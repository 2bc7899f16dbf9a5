"""An ensemble of multilayer perceptrons (ReLU hidden layers) evaluated in single precision, the
precision it was fitted in: the fast path's surrogate (`capsim.sensing.fastpath.surrogate.Surrogate`).

All members run at once: their first layers side by side as one matrix, the later layers as
batched matrix products. numpy has the lower call overhead for a few inputs, torch the faster
kernels for many; each batch size always takes the same route, so a reading does not depend on
what else was evaluated with it.
"""

from __future__ import annotations

import numpy as np

SMALL_BATCH = 64
"""Up to this many inputs the ensemble runs in numpy, beyond it in torch."""


class Ensemble:
    """The members' weights, stacked: first layer (in, members * width), then (members, in, out)."""

    def __init__(self, members: tuple[tuple[tuple[np.ndarray, np.ndarray], ...], ...]):
        def f32(a):
            return np.ascontiguousarray(a, dtype=np.float32)

        self.size = len(members)
        self.first = (f32(np.concatenate([m[0][0] for m in members], axis=1)),
                      f32(np.concatenate([m[0][1] for m in members])))
        self.later = [(f32(np.stack([m[i][0] for m in members])),
                       f32(np.stack([m[i][1] for m in members])[:, None, :]))
                      for i in range(1, len(members[0]))]
        self._torch = None

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """The members' mean output (N, out), float32, for inputs x (N, in), float32."""
        return self._numpy(x) if len(x) <= SMALL_BATCH else self._torch_mean(x)

    def _numpy(self, x: np.ndarray) -> np.ndarray:
        w0, b0 = self.first
        h = x @ w0
        h += b0
        h = np.maximum(h, 0.0, out=h).reshape(len(x), self.size, -1).transpose(1, 0, 2)
        for w, b in self.later[:-1]:
            h = np.matmul(h, w)
            h += b
            np.maximum(h, 0.0, out=h)
        w, b = self.later[-1]
        y = np.matmul(h, w)
        y += b
        return y.sum(axis=0) / self.size  # the same bits as y.mean(axis=0), with less overhead

    def _torch_mean(self, x: np.ndarray) -> np.ndarray:
        import torch

        if self._torch is None:  # torch tensors sharing the numpy weights' memory
            self._torch = [tuple(torch.from_numpy(a) for a in layer) for layer in (self.first, *self.later)]
        (w0, b0), *later = self._torch
        with torch.inference_mode():
            h = torch.addmm(b0, torch.from_numpy(x), w0).relu_()
            h = h.reshape(len(h), self.size, -1).transpose(0, 1)
            for w, b in later[:-1]:
                h = torch.baddbmm(b, h, w).relu_()
            w, b = later[-1]
            return torch.baddbmm(b, h, w).mean(dim=0).numpy()
