"""The joint objective ``V_R + V_P`` in PyTorch (autograd), for the benchmarks only.

Same architecture and costs as :class:`sysid_deep.objectives.CostGraph` with
``kind="joint"``: encoder, decoder and NARX networks sliced out of one flat parameter
vector laid out as ``net.layout`` (column-major blocks), the costs the logs of the
mean squared pixel errors, computed on PCA scores plus the frames' truncation
residual; ``loss_horizon = k`` rolls the NARX out ``k`` steps and decodes all
predictions in one batch, as CostGraph does (``k = 1`` is the paper's ``V_P``).
torch is an optional benchmark dependency (the ``bench`` extra); the library never
imports this module.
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
    loss_horizon : int, default 1
    dtype : torch.dtype, default torch.float64
    """

    def __init__(self, net, X, U, residual, n_pixels, loss_horizon=1, dtype=torch.float64):
        if getattr(net, "narx_linear", False) or getattr(net, "narx_bilinear", False):
            raise NotImplementedError("the reference has no linear or bilinear NARX term")
        self.dtype = dtype
        self.k = int(loss_horizon)
        self.n = int(net.order)
        self.m = int(net.latent_dim)
        X = np.asarray(X, dtype=float)
        self.N = X.shape[0]
        self.K = self.N - self.n
        # time along rows (the layout torch's matmul prefers): H_{k+1} = tanh(H_k W^T + b)
        self.X = torch.tensor(X, dtype=dtype)
        self.U = None if U is None else torch.tensor(np.asarray(U, dtype=float), dtype=dtype)
        n, N, k = self.n, self.N, self.k
        self.Ks = [N - n - j + 1 for j in range(1, k + 1)]
        # targets of every horizon stacked in time, as the decoder batch
        self.XP = torch.cat([self.X[n - 1 + j :] for j in range(1, k + 1)], dim=0).contiguous()
        r = np.asarray(residual, dtype=float)
        self.rR = float(r.sum())
        self.rP = float(sum(r[n - 1 + j :].sum() for j in range(1, k + 1)))
        self.cR = 1.0 / (2.0 * N * n_pixels)
        self.cP = 1.0 / (2.0 * sum(self.Ks) * n_pixels)
        self.size = net.layout.size
        self.layers = {name: self._layers(net, mlp) for name, mlp in
                       (("enc", net.encoder), ("dec", net.decoder), ("narx", net.narx))}
        # inputs of lag kk + 1 at step j (rows of U), constant: sliced once
        self.Ulags = None if self.U is None else [
            [self.U[n + j - 2 - kk : n + j - 2 - kk + self.Ks[j - 1]] for kk in range(n)] for j in range(1, k + 1)]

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
        n, Ks = self.n, self.Ks
        Z = self._mlp(self.layers["enc"], w, self.X)
        lags = [Z[n - 1 - kk : n - 1 - kk + Ks[0]] for kk in range(n)]
        preds = []
        for j in range(self.k):
            lags = [z[: Ks[j]] for z in lags]
            blocks = []
            for kk in range(n):
                blocks.append(lags[kk])
                if self.U is not None:
                    blocks.append(self.Ulags[j][kk])
            zhat = self._mlp(self.layers["narx"], w, torch.cat(blocks, dim=1))
            preds.append(zhat)
            lags = [zhat] + lags[:-1]
        ER = self.X - self._mlp(self.layers["dec"], w, Z)
        EP = self.XP - self._mlp(self.layers["dec"], w, preds[0] if self.k == 1 else torch.cat(preds, dim=0))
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
