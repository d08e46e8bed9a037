"""Multilayer perceptrons as CasADi graphs, and the one flat parameter vector.

Every network of the deep dynamical model (encoder ``g^-1``, decoder ``g``, NARX
predictor ``l``) is an :class:`MLP` acting on a *batch matrix* whose columns are time
steps, so one matrix product per layer serves the whole record. All parameters live
in one flat vector whose layout (:class:`Layout`) is the only place that knows where
each weight sits; CasADi graphs and numpy code slice it the same way (column-major,
as CasADi stores matrices).
"""

import casadi as ca
import numpy as np

from .predictor import bilinear_regressors

__all__ = ["Layout", "MLP", "AutoencoderNARX", "ACTIVATIONS"]

#: Activation name -> (CasADi function, numpy function).
ACTIVATIONS = {
    "tanh": (ca.tanh, np.tanh),
    "linear": (lambda x: x, lambda x: x),
}


class Layout:
    """Named blocks of a flat parameter vector.

    Parameters
    ----------
    blocks : list of (str, (rows, cols))
        Block names and matrix shapes, in storage order.

    Attributes
    ----------
    blocks : list of (str, (int, int))
        The blocks as given.
    offsets : dict of str -> (int, int, (int, int))
        Start, end and shape of every block in the flat vector.
    size : int
        Length of the flat vector.

    Raises
    ------
    ValueError
        Two blocks have the same name.

    Examples
    --------
    >>> lay = Layout([("W", (2, 3)), ("b", (2, 1))])
    >>> lay.size
    8
    >>> w = lay.pack({"W": np.arange(6.0).reshape(2, 3), "b": np.ones((2, 1))})
    >>> lay.unpack(w)["W"].tolist()
    [[0.0, 1.0, 2.0], [3.0, 4.0, 5.0]]
    """

    def __init__(self, blocks):
        self.blocks = [(str(n), (int(r), int(c))) for n, (r, c) in blocks]
        names = [n for n, _ in self.blocks]
        if len(set(names)) != len(names):
            raise ValueError(f"parameter block names must be unique, got {names}")
        self.offsets = {}
        pos = 0
        for name, (r, c) in self.blocks:
            self.offsets[name] = (pos, pos + r * c, (r, c))
            pos += r * c
        self.size = pos

    def __add__(self, other):
        return Layout(self.blocks + other.blocks)

    def indices(self, prefix):
        """Positions in the flat vector of every block whose name starts with ``prefix``.

        Parameters
        ----------
        prefix : str
            A block-name prefix such as ``"dec."``.

        Returns
        -------
        ndarray of int
            The positions, in storage order (empty when no block matches).
        """
        idx = [np.arange(a, b) for n, (a, b, _) in self.offsets.items() if n.startswith(prefix)]
        return np.concatenate(idx) if idx else np.zeros(0, dtype=int)

    def unpack(self, w):
        """Split a flat vector into its blocks, as matrices.

        Parameters
        ----------
        w : ndarray or casadi.MX or casadi.SX, shape (size,)
            The flat vector (blocks stored column-major).

        Returns
        -------
        dict of str -> matrix
            Every block in its shape, of the type of ``w``.
        """
        out = {}
        for name, (a, b, (r, c)) in self.offsets.items():
            if isinstance(w, np.ndarray):
                out[name] = w[a:b].reshape((r, c), order="F")
            else:
                out[name] = ca.reshape(w[a:b], r, c)
        return out

    def pack(self, values):
        """Pack block values into a flat numpy vector.

        Parameters
        ----------
        values : dict of str -> array_like
            Block values by name; missing blocks are zero.

        Returns
        -------
        ndarray, shape (size,)
            The flat vector, each block stored column-major.
        """
        w = np.zeros(self.size)
        for name, (a, b, (r, c)) in self.offsets.items():
            if name in values:
                w[a:b] = np.asarray(values[name], dtype=float).reshape((r, c)).ravel(order="F")
        return w


class MLP:
    """A fully connected network ``h_{k+1} = sigma_k(W_k h_k + b_k)``.

    Parameters
    ----------
    sizes : sequence of int
        Layer widths, input first (``[50, 25, 12, 6, 2]`` is the paper's encoder).
    activations : sequence of str
        One activation per layer (``len(sizes) - 1``), keys of :data:`ACTIVATIONS`.
    name : str
        Prefix of the parameter block names (``"enc"`` gives ``enc.W0``, ``enc.b0``...).

    Attributes
    ----------
    layout : Layout
        The weight and bias blocks of every layer.

    Raises
    ------
    ValueError
        Not one activation per layer, or an unknown activation.
    """

    def __init__(self, sizes, activations, name):
        self.sizes = [int(s) for s in sizes]
        self.activations = list(activations)
        if len(self.activations) != len(self.sizes) - 1:
            raise ValueError(
                f"{name}: need {len(self.sizes) - 1} activations for sizes {self.sizes}, "
                f"got {len(self.activations)}"
            )
        for a in self.activations:
            if a not in ACTIVATIONS:
                raise ValueError(f"activation must be one of {sorted(ACTIVATIONS)}, got {a!r}")
        self.name = name
        self.layout = Layout(
            [
                blk
                for k, (din, dout) in enumerate(zip(self.sizes[:-1], self.sizes[1:]))
                for blk in ((f"{name}.W{k}", (dout, din)), (f"{name}.b{k}", (dout, 1)))
            ]
        )

    @property
    def n_layers(self):
        """Number of layers (weight matrices)."""
        return len(self.sizes) - 1

    def __call__(self, params, H):
        """The network applied to the columns of ``H`` (CasADi or numpy).

        ``params`` is the dict of blocks from :meth:`Layout.unpack` (it may hold other
        networks' blocks too).
        """
        symbolic = not isinstance(H, np.ndarray)
        for k in range(self.n_layers):
            W, b = params[f"{self.name}.W{k}"], params[f"{self.name}.b{k}"]
            act = ACTIVATIONS[self.activations[k]][0 if symbolic else 1]
            if symbolic:
                H = act(ca.mtimes(W, H) + ca.repmat(b, 1, H.shape[1]))
            else:
                H = act(W @ H + b)
        return H


class AutoencoderNARX:
    """The architecture of the deep dynamical model: encoder, decoder and NARX.

    Parameters
    ----------
    n_in : int
        Dimension of the data the encoder sees (PCA scores, 50 in the paper).
    latent_dim : int
        Feature dimension ``m`` (2 in the paper).
    hidden : sequence of int
        Hidden widths of the encoder; the decoder mirrors them (paper: 25, 12, 6).
    narx_hidden : sequence of int
        Hidden widths of the NARX network ``l`` (paper: 4 for the pendulum, 5 for the tile).
    order : int
        NARX order ``n``: ``l`` sees ``z_{t-1}, u_{t-1}, ..., z_{t-n}, u_{t-n}``.
    nu : int
        Number of inputs (0 for none).
    narx_linear : bool, default False
        Add a linear term to the NARX network (see :meth:`step`).
    narx_bilinear : bool, default False
        Add a linear term in the products ``u_{t-k} z_{t-j}`` of every input and
        feature of the regressor (see :meth:`step`). Needs inputs (``nu > 0``).

    Attributes
    ----------
    encoder, decoder, narx : MLP
        The three networks (the decoder mirrors the encoder).
    layout : Layout
        The blocks of all three (and ``narx.L`` with ``narx_linear``, ``narx.B`` with
        ``narx_bilinear``) in one flat vector.

    Raises
    ------
    ValueError
        ``narx_bilinear`` without inputs (``nu = 0``).

    Notes
    -----
    Hidden layers and the feature layer use ``tanh`` (the paper's squashing function;
    on the feature layer it keeps ``z`` in ``[-1, 1]``, the paper's feature box). The
    decoder's output layer and the NARX output layer are linear, since PCA scores and
    the predicted features' pre-images are not bounded.
    """

    def __init__(self, n_in, latent_dim, hidden, narx_hidden, order, nu, narx_linear=False, narx_bilinear=False):
        self.n_in, self.latent_dim, self.order, self.nu = int(n_in), int(latent_dim), int(order), int(nu)
        enc_sizes = [self.n_in, *hidden, self.latent_dim]
        self.encoder = MLP(enc_sizes, ["tanh"] * (len(enc_sizes) - 1), "enc")
        self.decoder = MLP(enc_sizes[::-1], ["tanh"] * (len(enc_sizes) - 2) + ["linear"], "dec")
        narx_sizes = [self.order * (self.latent_dim + self.nu), *narx_hidden, self.latent_dim]
        self.narx = MLP(narx_sizes, ["tanh"] * (len(narx_sizes) - 2) + ["linear"], "narx")
        self.narx_linear = bool(narx_linear)
        self.layout = self.encoder.layout + self.decoder.layout + self.narx.layout
        if self.narx_linear:
            self.layout = self.layout + Layout([("narx.L", (self.latent_dim, narx_sizes[0]))])
        self.narx_bilinear = bool(narx_bilinear)
        if self.narx_bilinear:
            if self.nu == 0:
                raise ValueError("narx_bilinear needs inputs (nu > 0), got nu=0")
            n_products = self.order * self.latent_dim * self.order * self.nu
            self.layout = self.layout + Layout([("narx.B", (self.latent_dim, n_products))])

    def step(self, params, Phi):
        """Apply the one-step predictor ``l`` to the columns of a regressor matrix.

        With ``narx_linear`` it is ``MLP(Phi) + L Phi``, the linear-plus-nonlinear
        structure of MATLAB's nonlinear ARX models; otherwise the paper's MLP alone.
        With ``narx_bilinear`` it adds ``B (u (x) z)``, the products of every input
        and every feature of the regressor (:meth:`bilinear_regressors`). A planar
        pendulum seen on a circle of features turns by an angle that is affine in the
        torque, ``z_{t+1} ~ z_t + e (z_t - z_{t-1}) + b u_t J z_t`` (``J`` a quarter
        turn): the linear and bilinear terms hold it with a few parameters, which a
        small tanh network approximates poorly.

        Parameters
        ----------
        params : dict of str -> matrix
            The parameter blocks (from :meth:`Layout.unpack`).
        Phi : ndarray or casadi.MX, shape (order * (latent_dim + nu), K)
            Regressors (see :func:`sysid_deep.predictor.regressor`), one column per sample.

        Returns
        -------
        ndarray or casadi.MX, shape (latent_dim, K)
            The predicted next features.
        """
        out = self.narx(params, Phi)
        if self.narx_linear:
            out = out + _matmul(params["narx.L"], Phi)
        if self.narx_bilinear:
            out = out + _matmul(params["narx.B"], self.bilinear_regressors(Phi))
        return out

    def bilinear_regressors(self, Phi):
        """The products of every input and every feature of the regressors (``narx_bilinear``).

        :func:`sysid_deep.predictor.bilinear_regressors` of this network's order,
        feature dimension and inputs.

        Parameters
        ----------
        Phi : ndarray or casadi.MX, shape (order * (latent_dim + nu), K)
            Regressors ``[z_{t-1}; u_{t-1}; ...; z_{t-n}; u_{t-n}]``, one column per sample.

        Returns
        -------
        ndarray or casadi.MX
            The products, in the rows :func:`~sysid_deep.predictor.bilinear_regressors` gives them.
        """
        return bilinear_regressors(Phi, self.order, self.latent_dim, self.nu)

    @property
    def n_params(self):
        """Length of the flat parameter vector."""
        return self.layout.size


def _matmul(A, B):
    return A @ B if isinstance(B, np.ndarray) else ca.mtimes(A, B)
