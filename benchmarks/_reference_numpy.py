"""Hand-written numpy forward/backward pass of the joint objective ``V_R + V_P``.

The reference the CasADi-graph evaluators are measured against: the same model as
:class:`sysid_deep.objectives.CostGraph` with ``kind="joint"`` (encoder ``g^-1``,
decoder ``g``, NARX ``l``, ``tanh`` hidden layers, linear decoder output and NARX
output, the paper's costs in pixel space computed on PCA scores plus the truncation
residual), over the same flat parameter vector (the blocks of ``net.layout``,
column-major), written as one would by hand: one matrix product per layer and batch,
and the gradient by back-propagation.

``loss_horizon = k > 1`` is the model's multi-step term: the NARX is rolled out ``k``
steps from every origin, all ``k`` predictions go through one decoder batch, and
``V_P`` becomes the log of the mean squared error over all of them (as CostGraph
does). ``k = 1`` is the paper's ``V_P``.
"""

import numpy as np

__all__ = ["JointObjective"]


class JointObjective:
    """``w -> (J, dJ/dw)`` of the joint cost, numpy only.

    Parameters
    ----------
    net : sysid_deep.networks.AutoencoderNARX
        Without the optional linear NARX term.
    X : ndarray, shape (N, d)
        PCA scores, time first.
    U : ndarray, shape (N, nu) or None
        Scaled inputs.
    residual : ndarray, shape (N,)
        Truncation residuals of the frames.
    n_pixels : int
        ``M``.
    loss_horizon : int, default 1
    """

    def __init__(self, net, X, U, residual, n_pixels, loss_horizon=1):
        if getattr(net, "narx_linear", False) or getattr(net, "narx_bilinear", False):
            raise NotImplementedError("the reference has no linear or bilinear NARX term")
        self.net = net
        self.n = n = int(net.order)
        self.k = k = int(loss_horizon)
        self.Xt = np.ascontiguousarray(np.asarray(X, dtype=float).T)  # (d, N)
        self.N = N = self.Xt.shape[1]
        self.Ut = None if U is None else np.ascontiguousarray(np.asarray(U, dtype=float).T)
        r = np.asarray(residual, dtype=float)
        self.M = int(n_pixels)
        self.size = net.layout.size
        self.enc = self._layers(net.encoder)
        self.dec = self._layers(net.decoder)
        self.narx = self._layers(net.narx)
        self.m = m = net.latent_dim
        self.nu = nu = 0 if U is None else self.Ut.shape[0]
        self.K = [N - n - j + 1 for j in range(1, k + 1)]
        self.rR = float(r.sum())
        self.rP = float(sum(r[n - 1 + j :].sum() for j in range(1, k + 1)))
        self.countP = sum(self.K)
        # targets of every horizon side by side, as the decoder batch
        self.XtP = np.ascontiguousarray(np.concatenate([self.Xt[:, n - 1 + j :] for j in range(1, k + 1)], axis=1))
        # where lag kk + 1 of step j comes from: ("z", first column of Z) or ("p", step)
        self.src = []
        lags = [("z", n - 1 - kk) for kk in range(n)]
        for j in range(1, k + 1):
            if j > 1:
                lags = [("p", j - 2)] + lags[:-1]
            self.src.append(list(lags))
        # regressor buffers with their (constant) input rows filled once
        self.Phi = []
        for j in range(1, k + 1):
            Kj = self.K[j - 1]
            P = np.empty((n * (m + nu), Kj))
            for kk in range(n):
                if nu:
                    r0 = kk * (m + nu) + m
                    s = n + j - 2 - kk
                    P[r0 : r0 + nu] = self.Ut[:, s : s + Kj]
            self.Phi.append(P)

    def _layers(self, mlp):
        """(W slice, b slice, shape, tanh?) of every layer of ``mlp``."""
        out = []
        for k in range(mlp.n_layers):
            aw, bw, shw = self.net.layout.offsets[f"{mlp.name}.W{k}"]
            ab, bb, _ = self.net.layout.offsets[f"{mlp.name}.b{k}"]
            out.append((slice(aw, bw), slice(ab, bb), shw, mlp.activations[k] == "tanh"))
        return out

    @staticmethod
    def _forward(layers, w, H):
        """Activations of every layer (input first) and the weight matrices."""
        hs, Ws = [H], []
        for sw, sb, shw, tanh in layers:
            W = w[sw].reshape(shw, order="F")
            A = W @ H
            A += w[sb][:, None]
            if tanh:
                np.tanh(A, out=A)
            hs.append(A)
            Ws.append(W)
            H = A
        return hs, Ws

    @staticmethod
    def _backward(layers, hs, Ws, G, grad):
        """Back-propagate ``G = dJ/d(output)``; accumulates into ``grad``, returns dJ/d(input)."""
        for k in range(len(layers) - 1, -1, -1):
            sw, sb, shw, tanh = layers[k]
            if tanh:
                G *= 1.0 - hs[k + 1] * hs[k + 1]
            grad[sb] += G.sum(axis=1)
            grad[sw] += (G @ hs[k].T).ravel(order="F")
            G = Ws[k].T @ G
        return G

    def __call__(self, w):
        w = np.asarray(w, dtype=float).ravel()
        n, m, nu, K = self.n, self.m, self.nu, self.K
        grad = np.zeros(self.size)
        # encoder on every frame
        he, We = self._forward(self.enc, w, self.Xt)
        Z = he[-1]
        # NARX rolled out k steps from every origin
        hn, Wn, preds = [], [], []
        for j in range(self.k):
            Phi = self.Phi[j]
            for kk, (kind, s) in enumerate(self.src[j]):
                r0 = kk * (m + nu)
                Phi[r0 : r0 + m] = Z[:, s : s + K[j]] if kind == "z" else preds[s][:, : K[j]]
            h, W_ = self._forward(self.narx, w, Phi)
            hn.append(h)
            Wn = W_
            preds.append(h[-1])
        # decoder: reconstruction on Z, predictions of every horizon in one batch
        hd, Wd = self._forward(self.dec, w, Z)
        hp, _ = self._forward(self.dec, w, preds[0] if self.k == 1 else np.concatenate(preds, axis=1))
        ER = self.Xt - hd[-1]
        EP = self.XtP - hp[-1]
        SR = float(np.vdot(ER, ER)) + self.rR
        SP = float(np.vdot(EP, EP)) + self.rP
        J = np.log(SR / (2.0 * self.N * self.M)) + np.log(SP / (2.0 * self.countP * self.M))
        # backward: dJ/dXr = -2 ER / SR, dJ/dXp = -2 EP / SP
        GZ = self._backward(self.dec, hd, Wd, ER * (-2.0 / SR), grad)
        GP = self._backward(self.dec, hp, Wd, EP * (-2.0 / SP), grad)
        Gp, col = [], 0
        for j in range(self.k):
            Gp.append(np.array(GP[:, col : col + K[j]]))
            col += K[j]
        for j in range(self.k - 1, -1, -1):
            GPhi = self._backward(self.narx, hn[j], Wn, Gp[j], grad)
            for kk, (kind, s) in enumerate(self.src[j]):
                r0 = kk * (m + nu)
                if kind == "z":
                    GZ[:, s : s + K[j]] += GPhi[r0 : r0 + m]
                else:
                    Gp[s][:, : K[j]] += GPhi[r0 : r0 + m]
        self._backward(self.enc, he, We, GZ, grad)
        return J, grad
