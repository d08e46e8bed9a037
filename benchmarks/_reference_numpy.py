"""Hand-written numpy forward/backward pass of the joint objective ``V_R + V_P``.

The reference the CasADi-graph evaluators are measured against: the same model as
:class:`sysid_deep.objectives.CostGraph` with ``kind="joint"`` and
``loss_horizon=1`` (encoder ``g^-1``, decoder ``g``, NARX ``l``, ``tanh`` hidden
layers, linear decoder output and NARX output, the paper's costs in pixel space
computed on PCA scores plus the truncation residual), over the same flat parameter
vector (the blocks of ``net.layout``, column-major), written as one would by hand:
one matrix product per layer and batch, and the gradient by back-propagation.

``fused_decoder=True`` runs the decoder once on ``[Z, Zhat]`` (798 columns)
instead of twice (400 and 398), one BLAS call per layer fewer each way; the
costs are the same.
"""

import numpy as np

__all__ = ["JointObjective"]


class JointObjective:
    """``w -> (J, dJ/dw)`` of the joint cost, numpy only.

    Parameters
    ----------
    net : sysid_deep.networks.AutoencoderNARX
    X : ndarray, shape (N, d)
        PCA scores, time first.
    U : ndarray, shape (N, nu) or None
        Scaled inputs.
    residual : ndarray, shape (N,)
        Truncation residuals of the frames.
    n_pixels : int
        ``M``.
    fused_decoder : bool, default False
    """

    def __init__(self, net, X, U, residual, n_pixels, fused_decoder=False):
        self.net = net
        self.n = int(net.order)
        self.Xt = np.ascontiguousarray(np.asarray(X, dtype=float).T)  # (d, N)
        self.N = self.Xt.shape[1]
        self.Ut = None if U is None else np.ascontiguousarray(np.asarray(U, dtype=float).T)
        r = np.asarray(residual, dtype=float)
        self.rR, self.rP = float(r.sum()), float(r[self.n:].sum())
        self.M = int(n_pixels)
        self.fused = bool(fused_decoder)
        self.size = net.layout.size
        self.enc = self._layers(net.encoder)
        self.dec = self._layers(net.decoder)
        self.narx = self._layers(net.narx)
        self.m = net.latent_dim
        self.nu = 0 if U is None else self.Ut.shape[0]
        n, N = self.n, self.N
        K = N - n
        self.K = K
        # regressor rows: [z_{t-1}; u_{t-1}; ...; z_{t-n}; u_{t-n}], lag k+1 of origin o is time o-k
        self.lags = [n - 1 - k for k in range(n)]
        self.Phi = np.empty((n * (self.m + self.nu), K))
        for k, s in enumerate(self.lags):
            if self.nu:
                r0 = k * (self.m + self.nu) + self.m
                self.Phi[r0 : r0 + self.nu] = self.Ut[:, s : s + K]
        self.XtP = np.ascontiguousarray(self.Xt[:, n:])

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
        n, K, m, nu = self.n, self.K, self.m, self.nu
        grad = np.zeros(self.size)
        # encoder on every frame
        he, We = self._forward(self.enc, w, self.Xt)
        Z = he[-1]
        # NARX one-step predictions from the measured features
        Phi = self.Phi
        for k, s in enumerate(self.lags):
            r0 = k * (m + nu)
            Phi[r0 : r0 + m] = Z[:, s : s + K]
        hn, Wn = self._forward(self.narx, w, Phi)
        Zp = hn[-1]
        if self.fused:
            hd, Wd = self._forward(self.dec, w, np.concatenate((Z, Zp), axis=1))
            ER = self.Xt - hd[-1][:, : self.N]
            EP = self.XtP - hd[-1][:, self.N :]
        else:
            hd, Wd = self._forward(self.dec, w, Z)
            hp, _ = self._forward(self.dec, w, Zp)
            ER = self.Xt - hd[-1]
            EP = self.XtP - hp[-1]
        SR = float(np.vdot(ER, ER)) + self.rR
        SP = float(np.vdot(EP, EP)) + self.rP
        J = np.log(SR / (2.0 * self.N * self.M)) + np.log(SP / (2.0 * K * self.M))
        # backward: dJ/dXr = -2 ER / SR, dJ/dXp = -2 EP / SP
        if self.fused:
            G = np.concatenate((ER * (-2.0 / SR), EP * (-2.0 / SP)), axis=1)
            Gz = self._backward(self.dec, hd, Wd, G, grad)
            GZ, GZp = Gz[:, : self.N], Gz[:, self.N :]
        else:
            GZ = self._backward(self.dec, hd, Wd, ER * (-2.0 / SR), grad)
            GZp = self._backward(self.dec, hp, Wd, EP * (-2.0 / SP), grad)
        GPhi = self._backward(self.narx, hn, Wn, np.ascontiguousarray(GZp), grad)
        GZ = np.array(GZ)
        for k, s in enumerate(self.lags):
            r0 = k * (m + nu)
            GZ[:, s : s + K] += GPhi[r0 : r0 + m]
        self._backward(self.enc, he, We, GZ, grad)
        return J, grad
