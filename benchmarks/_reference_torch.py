"""The joint objective ``V_R + V_P`` in PyTorch (autograd), for the benchmarks only.

Same architecture and costs as :class:`sysid_deep.objectives.CostGraph` with
``kind="joint"``, ``loss_horizon=1``: encoder, decoder and NARX networks sliced out
of one flat parameter vector laid out as ``net.layout`` (column-major blocks), the
costs the logs of the mean squared pixel errors, computed on PCA scores plus the
frames' truncation residual. torch is an optional benchmark dependency (the
``bench`` extra); the library never imports this module.
"""

import numpy as np
import torch

__all__ = ["TorchJointObjective"]


class TorchJointObjective:
    """``V_R + V_P`` over a flat parameter tensor.

    Parameters
    ----------
    net : sysid_deep.networks.AutoencoderNARX
    X : ndarray, shape (N, d)
        PCA scores, time first.
    U : ndarray, shape (N, nu) or None
        Scaled inputs.
    residual : ndarray, shape (N,)
    n_pixels : int
    dtype : torch.dtype, default torch.float64
    """

    def __init__(self, net, X, U, residual, n_pixels, dtype=torch.float64):
        self.dtype = dtype
        self.n = int(net.order)
        self.m = int(net.latent_dim)
        X = np.asarray(X, dtype=float)
        self.N = X.shape[0]
        self.K = self.N - self.n
        # time along rows (the layout torch's matmul prefers): H_{k+1} = tanh(H_k W^T + b)
        self.X = torch.tensor(X, dtype=dtype)
        self.XP = self.X[self.n :].contiguous()
        self.U = None if U is None else torch.tensor(np.asarray(U, dtype=float), dtype=dtype)
        r = np.asarray(residual, dtype=float)
        self.rR, self.rP = float(r.sum()), float(r[self.n :].sum())
        self.cR = 1.0 / (2.0 * self.N * n_pixels)
        self.cP = 1.0 / (2.0 * self.K * n_pixels)
        self.size = net.layout.size
        self.layers = {name: self._layers(net, mlp) for name, mlp in
                       (("enc", net.encoder), ("dec", net.decoder), ("narx", net.narx))}
        self.lags = [self.n - 1 - k for k in range(self.n)]
        # the input columns of the regressor are constant: stack them once
        if self.U is not None:
            self.Ulags = [self.U[s : s + self.K] for s in self.lags]

    @staticmethod
    def _layers(net, mlp):
        out = []
        for k in range(mlp.n_layers):
            aw, bw, (r, c) = net.layout.offsets[f"{mlp.name}.W{k}"]
            ab, bb, _ = net.layout.offsets[f"{mlp.name}.b{k}"]
            out.append((aw, bw, r, c, ab, bb, mlp.activations[k] == "tanh"))
        return out

    @staticmethod
    def _mlp(layers, w, H):
        for aw, bw, r, c, ab, bb, tanh in layers:
            # block stored column-major as (r, c): its row-major view (c, r) is W^T
            Wt = w[aw:bw].view(c, r)
            H = torch.addmm(w[ab:bb], H, Wt)
            if tanh:
                H = torch.tanh(H)
        return H

    def cost(self, w):
        """The joint cost (a 0-d tensor) at the flat parameter tensor ``w``."""
        Z = self._mlp(self.layers["enc"], w, self.X)
        blocks = []
        for k, s in enumerate(self.lags):
            blocks.append(Z[s : s + self.K])
            if self.U is not None:
                blocks.append(self.Ulags[k])
        Zp = self._mlp(self.layers["narx"], w, torch.cat(blocks, dim=1))
        ER = self.X - self._mlp(self.layers["dec"], w, Z)
        EP = self.XP - self._mlp(self.layers["dec"], w, Zp)
        V_R = torch.log(((ER * ER).sum() + self.rR) * self.cR)
        V_P = torch.log(((EP * EP).sum() + self.rP) * self.cP)
        return V_R + V_P

    def parameters(self, w):
        """A leaf tensor of this objective's dtype holding the numpy vector ``w``."""
        return torch.tensor(np.asarray(w, dtype=float), dtype=self.dtype).requires_grad_(True)

    def fun_grad(self, w):
        """``(J, dJ/dw)`` as (float, float64 ndarray) for a numpy ``w``."""
        p = self.parameters(w)
        J = self.cost(p)
        J.backward()
        return float(J.detach()), p.grad.numpy().astype(np.float64)
