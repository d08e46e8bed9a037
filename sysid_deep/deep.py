"""The deep dynamical model: auto-encoder features and a NARX predictor, trained by PEM.

:class:`DeepDynamicalModel` is the paper's model. Frames are reduced by PCA (fitted
on the training data), an encoder ``g^-1`` maps the scores to features ``z_t``, a
NARX network ``l`` predicts ``z_t`` from the ``n`` past features and inputs, and a
decoder ``g`` maps features back. ``training="joint"`` minimises ``V_R + V_P`` over
all parameters; ``training="separate"`` minimises ``V_R`` over the auto-encoder and
then ``V_P`` over the NARX with the auto-encoder fixed.
"""

import copy
import numbers

import casadi as ca
import numpy as np
from sklearn.base import clone
from sklearn.utils.validation import check_is_fitted

from .base import DISTURBANCE_HORIZONS, DynamicModel
from .checks import check_choice, check_flags, check_int, check_positive, check_random_state
from .data import as_float_array, record_list
from .exceptions import ConvergenceWarning, DataError, warn_external
from .networks import AutoencoderNARX
from .objectives import CostGraph
from .optimizers import HESSIANS, SOLVERS, PlateauRule, TrainingResult, minimize
from .predictor import filtered, fit_gain, regressor, rollout
from .manifold import manifold_embedding
from .pretraining import (MANIFOLDS, fit_to_embedding, init_narx, narx_output_layer,
                          pretrain_autoencoder)
from .stages import training_stages

__all__ = ["DeepDynamicalModel"]

TRAININGS = ("joint", "separate")
#: the stopping rule at the plateau: window, and the tolerance of plateau_tol="auto"
#: on the validation cost and on the training cost (measured: docs/performance.md)
PLATEAU_WINDOW, PLATEAU_TOL_VALIDATION, PLATEAU_TOL_TRAINING = 200, 2e-3, 2e-2
PRETRAININGS = ("pca", "slow") + MANIFOLDS
NARX_INITS = ("joint", "linear-first")
#: the values of ``observer``
OBSERVERS = (None, "scalar")


def _window_starts(rng, N, L, B, lengths=None):
    """The first rows of ``B`` random windows of ``L`` samples, each within one record.

    Parameters
    ----------
    rng : numpy.random.Generator
        Draws the windows.
    N : int
        Rows of the records end to end.
    L : int
        Samples per window (at most the shortest record).
    B : int
        Number of windows.
    lengths : sequence of int, optional
        The records' lengths (None: one record of ``N``).

    Returns
    -------
    ndarray of int, shape (B,)
        Uniform over every window that lies in one record: ``rng.integers(0, N - L + 1)``
        for one record.
    """
    if lengths is None:
        return rng.integers(0, N - L + 1, size=B)
    firsts = np.concatenate([a + np.arange(T - L + 1) for a, T in zip(np.cumsum((0,) + tuple(lengths[:-1])), lengths)])
    return firsts[rng.integers(0, firsts.size, size=B)]


def _widths(value):
    """The layer widths of a ``hidden`` / ``narx_hidden`` setting (an int is one layer)."""
    return (value,) if isinstance(value, numbers.Integral) else tuple(value)


class DeepDynamicalModel(DynamicModel):
    """Deep dynamical model from image pixels (Wahlström, Schön and Deisenroth).

    Parameters
    ----------
    order : int, default 2
        NARX order ``n``: the predictor sees ``z_{t-1}, u_{t-1}, ..., z_{t-n}, u_{t-n}``.
    latent_dim : int, default 2
        Feature dimension (2 in both of the paper's experiments).
    hidden : sequence of int, default (25, 12, 6)
        Hidden widths of the encoder; the decoder mirrors them. The paper's pendulum
        uses 50-25-12-6-2 (this default), its tile 50-25-12-8-2.
    narx_hidden : sequence of int, default (4,)
        Hidden widths of the NARX network (paper: 6-4-2 for the pendulum, 8-5-2 for the
        tile, the first number being ``order * (latent_dim + nu)``).
    pca_components : int, "auto" or None, default 50
        Outputs with more channels than this (frames) are reduced by PCA fitted on the
        training data; None uses the outputs as they are. ``"auto"`` reduces image
        data to the fewest components whose residual on the training frames is a
        tenth of their frame-to-frame change (:func:`~sysid_deep.preprocessing.auto_pca`);
        the fitted number is ``pca_.n_components``.
    training : {"joint", "separate"}, default "joint"
        The paper's joint (``V_R + V_P``) or separate (``V_R``, then ``V_P``) training.
    solver : {"bfgs", "ipopt"}, default "bfgs"
        Limited-memory BFGS on the exact CasADi gradient, or IPOPT.
    max_iter : int, default 3000
        Iteration limit of each training stage.
    tol : float, default 1e-10
        Convergence tolerance handed to the solver.
    loss_horizon : int, default 4
        ``k > 1`` trains on the 1..k-step prediction errors of the rolled-out NARX
        (beyond the paper; its Discussion tried it); 1 is the paper's ``V_P``. With
        one-step errors alone the NARX's errors along directions the decoder ignores
        are free, and they make the rolled-out predictions drift; a longer loss keeps
        long horizons accurate at the price of a blurrier decoder (under a squared
        error the best prediction of an uncertain future frame is a blurred one, and
        one decoder serves every horizon). For sharp reconstructions and short
        horizons keep it and add ``refine_decoder=True``. The measurements behind the
        default: docs/reproduction.md, "Measured choices behind the defaults".
    n_restarts : int, default 1
        Trainings from different NARX initialisations; the best is kept, judged on
        ``validation_data`` when given (never on test data), else on the training cost.
        Restarts differ noticeably on the validation cost; use several with validation
        data for numbers you report (the reproduction uses 4; docs/reproduction.md).
    early_stopping : bool, default True
        With validation data, stop when the validation cost has not improved for
        ``patience`` iterations. The best point on validation data is returned
        whenever validation data is given.
    patience : int, default 500
        Iterations without improvement of the validation cost before early stopping.
    plateau_window : int, default 200
        Iterations over which the plateau rule below measures the decrease.
    plateau_tol : float, "auto" or None, default "auto"
        The stopping rule at the plateau: each training stage ends when its cost
        (on ``validation_data`` when given, else on the training data) fell by less
        than ``plateau_tol`` in the last ``plateau_window`` iterations. The costs are
        log mean squared errors, so ``plateau_tol`` is a relative decrease of the
        error. ``"auto"``: 0.002 on the validation cost, 0.02 on the training cost
        (which keeps falling steadily after the validation cost has levelled off).
        None (or 0) trains to ``max_iter`` or ``patience``. The defaults are measured
        in docs/performance.md.
    hessian : {"limited-memory", "exact"}, default "limited-memory"
        IPOPT's Hessian (exact is for small networks only).
    pretraining : {"slow", "pca", "isomap"}, default "slow"
        ``"pca"`` is the paper's layer-wise PCA initialisation. ``"slow"`` is the same
        except for the feature layer, whose directions are the slowest features (slow
        feature analysis) of its input rather than the principal ones: the paper's
        Discussion notes that PCA pre-training ignores the dynamics; for a rotating
        arm the top principal directions mix angular harmonics into a folded curve,
        the slowest ones give a closed loop ordered by the angle. ``"isomap"``
        (manifold learning): from the ``"pca"`` start, the encoder is regressed onto
        an Isomap embedding of the training frames over the graph of the frames that
        overlap, and the decoder from it back to the PCA scores
        (:func:`~sysid_deep.manifold.manifold_embedding`,
        :func:`~sysid_deep.pretraining.fit_to_embedding`); every frame of every
        record is embedded together. Frames of a small object far apart are all
        equally far in pixels, so neither PCA nor slowness can order them, and on
        the tile both fold; the overlap graph orders them (measured in
        docs/state.md, "Session 9"). Up to 1000 training frames the embedding is
        the exact one (``N x N`` memory, an ``O(N^3)`` eigendecomposition); above,
        landmark Isomap over a sparse graph, whose memory grows as ``N``
        (:data:`~sysid_deep.manifold.EXACT_MAX_FRAMES`); ``verbose`` above 0
        prints its steps.
    narx_linear : bool, default False
        Add a linear term to the NARX network (``l(phi) = MLP(phi) + L phi``, the
        structure of MATLAB's nonlinear ARX models).
    narx_bilinear : bool, default False
        Add a term linear in the products ``u_{t-k} z_{t-j}`` of every input and
        feature the NARX sees (``l(phi) = MLP(phi) + B (u (x) z)``, with
        ``narx_linear`` also ``+ L phi``). Its weights start at zero, so training
        starts from the model without it. Needs inputs. A pendulum seen on a circle
        of features turns by an angle affine in the torque, a rotation these terms
        hold with few parameters (measured in docs/state.md).
    narx_init : {"joint", "linear-first"}, default "joint"
        How the NARX's output layer and structured terms start (and are refitted
        after the auto-encoder stage of separate training), both by least squares on
        the pre-trained features. ``"joint"``: the output layer and ``L`` in one
        fit, ``B`` at zero. ``"linear-first"``: ``L`` and ``B`` are the least-squares
        fit of the next features on the regressors and their ``u (x) z`` products,
        and the output layer fits what they leave, so training starts from the best
        linear (plus bilinear) predictor of the features. The same as ``"joint"``
        without ``narx_linear`` or ``narx_bilinear``.
    refine_decoder : bool, default False
        After training, refit the decoder alone on the paper's one-step ``V_R + V_P``,
        the encoder and the NARX (every feature and predicted feature) held. The
        multi-step loss blurs the decoder, because the best squared-error prediction
        of an uncertain frame is a blurred one; the refit sharpens it for
        reconstruction and short horizons at the price of long ones (measured with
        ``validation/tradeoff.py``: docs/reproduction.md, "Measured choices behind the
        defaults"). Restarts are then compared on the
        refit's (one-step) validation cost. Meant for joint training: after separate
        training the decoder already minimises V_R for its encoder, and the refit
        trades V_R for V_P. ``max_iter`` applies to the refit as to every stage.
    refine_narx : int, default 0
        After training (before ``refine_decoder``'s refit), refit the NARX alone on
        the 1..``refine_narx``-step prediction error of the features themselves, the
        encoder and decoder held; 0 does not. The cost is ``V_F``, the log mean squared
        feature error over the features' variance, scored in feature space rather than
        through the decoder, whose blur hides where a predicted frame is. Restarts are
        then compared on its validation value. On the pendulum at ``order=2``
        ``refine_narx=8`` lowers the 8-step angle error in the median of five seeds and
        raises FIT_8 on each; on the tile, whose features fold, it lowers FIT_8 (docs/state.md,
        "Where the pendulum's angle error comes from").
    denoising : float, default 0.0
        Train a denoising auto-encoder (Vincent et al. 2008; the paper's future work):
        the encoder sees the training outputs corrupted by Gaussian noise of this
        standard deviation (in the outputs' units: gray levels for frames), while
        every cost is measured against the outputs as given. For frames with PCA the
        noise is drawn on the PCA scores, which is exactly the part of i.i.d. pixel
        noise the encoder would see through the orthonormal basis. One corruption is
        drawn per restart (seeded by ``random_state``); validation costs use the
        validation data as given. 0 trains the plain auto-encoder.
    subsequence_length : int or None, default None
        Train on random subsequences of the training record instead of the whole of it
        (truncated rollouts, as SUBNET's encoder method trains; for long records, where
        an iteration on the full batch costs too much time or memory). Each round draws
        ``n_subsequences`` windows of this many samples (at least ``order`` plus the
        longest loss horizon plus 1, else a ValueError before any data), uniformly
        from the record, and runs ``resample_every`` solver iterations on them (L-BFGS needs one fixed
        objective for its line search and memory; each round starts a fresh memory from
        the previous round's parameters). The plateau rule and ``max_iter`` count the
        iterations of all rounds; the rule is checked at the end of each round, on the
        validation cost when ``validation_data`` is given, else on the training cost of
        one fixed draw of windows (the same for every round and restart, so the costs
        compared are like for like). With validation data the parameters of the round
        best on it are kept (``patience`` does not apply within a round: rounds are
        short, and the plateau rule ends the training); without, those of the last
        round, whose cost on the fixed windows is then the stage's ``fun`` and the
        score that compares restarts. None (default) trains on the full
        batch; a window covering the record (one window of ``N`` samples,
        ``resample_every >= max_iter``) is the full batch.
    n_subsequences : int, default 16
        Windows per round (with ``subsequence_length``).
    resample_every : int, default 100
        Solver iterations per draw of windows (with ``subsequence_length``).
    output_disturbance : {"persistent", None}, default "persistent"
        A model of what the features miss (None: none, the paper's method). ``"persistent"``: the ``p``-step prediction
        of ``y_t`` adds ``c_p`` times the residual of the frame measured at ``t - p``
        (the frame minus its reconstruction), ``c_p`` fitted by least squares on the
        training records after the networks (``disturbance_coef_``; the mechanism,
        shared with N4SID, is in the Notes of :class:`~sysid_deep.base.DynamicModel`).
        The detail two features cannot encode (a fine shape, a drawn torque arrow) is
        mostly the same in consecutive frames, so the one-step prediction keeps it
        from the last frame, as the previous-frame predictor does, while the model
        moves what it encodes; the coefficients fall to about 0 by ``p = 3-5``.
        Measured in docs/suite.md ("An output disturbance model"): the default since
        it was measured better on the paper's two experiments and on every system of
        the suite (files saved before without the setting load with None).
    shrinkage : {None, "mean"}, default None
        ``"mean"``: each ``p``-step prediction (``p >= 1``, with the output
        disturbance correction if any) is moved part of the way to the mean training
        frame, ``(1 - a_p) yhat_p + a_p m``, ``a_p`` in [0, 1] fitted by least
        squares on the training record after the model (``shrinkage_coef_``; the
        mechanism, the same for every model, is in the Notes of
        :class:`~sysid_deep.base.DynamicModel`). Under a squared error the mean frame
        is the best guess of a frame the model cannot predict, so uncertain
        long-horizon predictions gain from it. Measured in docs/suite.md
        ("Shrinkage towards the mean frame").
    observer : {None, "scalar"}, default None
        Where the ``p``-step predictions start (and the reconstruction, ``p = 0``, and
        the history :meth:`simulate` starts from). None: the encoded frames
        ``z_t = g^-1(y_t)``, the paper's method. ``"scalar"``: the features filtered
        along the record by a predictor-corrector with the NARX as predictor,
        ``zf_t = (1 - k) l(zf_{t-1}, u_{t-1}, ..., zf_{t-n}, u_{t-n}) + k g^-1(y_t)``
        (:func:`~sysid_deep.predictor.filtered`), so that a prediction starts from a
        state that uses the whole past rather than the last ``order`` frames alone,
        as N4SID's Kalman filter does. The gain ``k`` in [0, 1] is fitted after the
        networks (training does not see it; ``observer_gain_``) by minimising the
        squared 1..10-step prediction error on the training records
        (:func:`~sysid_deep.predictor.fit_gain`); the output disturbance
        coefficients and the shrinkage weights are then fitted on the filtered
        predictions. ``k = 1`` gives the model without it; :meth:`with_observer`
        adds it to a trained model. With noisy frames the
        encoded last frames carry the camera's noise into every prediction, and the
        fitted gain falls (about 0.8 at 5 % pixel noise on the ball, 0.4 at 100 %,
        where FIT_8 rises by 1.5 points); measured in docs/suite.md ("What limits the
        relative degradation under noise"). On clean frames the gain is about 1 (the
        paper's pendulum 1.0, its tile 0.98). :meth:`encode`, :meth:`casadi_functions`
        and the MPC built on them read the frames without it.
    n_jobs : int or None, default None
        Number of joblib workers for the restarts (None: joblib's default, one unless a
        ``joblib.parallel_config`` says otherwise, e.g. a dask cluster; -1: one per
        core). The restarts are independent and deterministic, so the fitted model
        is the serial run's; workers show joblib's progress instead of bars.
    random_state : int, numpy Generator or None
        Seeds the NARX initialisation of every restart (and the corruption of
        ``denoising``); the PCA pre-training is deterministic.
    verbose : int, default 1
        0 silent; 1 a progress bar (tqdm, when installed, else progress lines) with
        the iteration, cost, V_P, V_R and validation FIT_1; 2 progress lines and the
        solver's own output.

    Attributes
    ----------
    params_ : ndarray
        The flat parameter vector (layout in ``net_.layout``).
    net_ : AutoencoderNARX
        The architecture.
    pca_ : PixelPCA or None
    u_mean_, u_scale_ : ndarray
        Input normalisation applied before the networks.
    training_result_ : TrainingResult
        Of the kept restart (its last stage); ``stage_results_`` holds every stage.
    restart_scores_ : ndarray
        The score of every restart (validation or training cost).
    interrupted_ : bool
        Whether Ctrl-C ended the fit (in any restart; the kept one may have finished).
    V_P_, V_R_ : float
        The paper's costs on the training data, as trained (``V_P_`` without the
        ``output_disturbance`` correction, which :func:`~sysid_deep.costs` includes).
    disturbance_coef_ : ndarray of shape (10,) or None
        ``c_1 .. c_10`` of ``output_disturbance="persistent"``; None without it.
    shrinkage_coef_, shrinkage_target_ : ndarray or None
        ``a_1 .. a_10`` and the mean training frame of ``shrinkage="mean"``; None
        without it.
    observer_gain_ : float or None
        The gain ``k`` of ``observer="scalar"``; None without it.
    n_initial_ : int
        Samples of history needed before a prediction: the fitted order, read from
        ``net_.order`` (the one place it is stored).

    Examples
    --------
    >>> from sysid_deep.experiments import pendulum               # doctest: +SKIP
    >>> train, val = pendulum(seed=0), pendulum(seed=1)           # doctest: +SKIP
    >>> model = DeepDynamicalModel(random_state=0).fit(train, validation_data=val)  # doctest: +SKIP
    >>> yhat = model.predict(val, horizon=8)                      # doctest: +SKIP
    """

    # files saved before output_disturbance existed were fitted without it
    _defaults_before = {"output_disturbance": None}

    def __init__(self, order=2, latent_dim=2, hidden=(25, 12, 6), narx_hidden=(4,), pca_components=50,
                 training="joint", solver="bfgs", max_iter=3000, tol=1e-10, loss_horizon=4,
                 n_restarts=1, early_stopping=True, patience=500, plateau_window=PLATEAU_WINDOW,
                 plateau_tol="auto", hessian="limited-memory", pretraining="slow", narx_linear=False,
                 narx_bilinear=False, narx_init="joint", refine_decoder=False, refine_narx=0, denoising=0.0, subsequence_length=None, n_subsequences=16,
                 resample_every=100, output_disturbance="persistent", shrinkage=None, observer=None, n_jobs=None,
                 random_state=None, verbose=1):
        self.order = order
        self.latent_dim = latent_dim
        self.hidden = hidden
        self.narx_hidden = narx_hidden
        self.pca_components = pca_components
        self.training = training
        self.solver = solver
        self.max_iter = max_iter
        self.tol = tol
        self.loss_horizon = loss_horizon
        self.n_restarts = n_restarts
        self.early_stopping = early_stopping
        self.patience = patience
        self.plateau_window = plateau_window
        self.plateau_tol = plateau_tol
        self.hessian = hessian
        self.pretraining = pretraining
        self.narx_linear = narx_linear
        self.narx_bilinear = narx_bilinear
        self.narx_init = narx_init
        self.refine_decoder = refine_decoder
        self.refine_narx = refine_narx
        self.denoising = denoising
        self.subsequence_length = subsequence_length
        self.n_subsequences = n_subsequences
        self.resample_every = resample_every
        self.output_disturbance = output_disturbance
        self.shrinkage = shrinkage
        self.observer = observer
        self.n_jobs = n_jobs
        self.random_state = random_state
        self.verbose = verbose

    @property
    def method_name(self):
        """The method of this model: its ``training``, ``"joint"`` or ``"separate"``."""
        return self.training

    # -- fitting --------------------------------------------------------------------
    def _check_settings(self):
        """Validate the settings (before any work: :meth:`DynamicModel.fit` calls it first)."""
        for name, low in (("order", 1), ("latent_dim", 1), ("max_iter", 0), ("loss_horizon", 1),
                          ("n_restarts", 1), ("patience", 1), ("plateau_window", 1), ("n_subsequences", 1),
                          ("resample_every", 1), ("refine_narx", 0)):
            check_int(getattr(self, name), name, low)
        check_int(self.subsequence_length, "subsequence_length", 1, allow_none=True)
        self._check_pca_components()
        check_choice(self.training, "training", TRAININGS)
        need, why = self._min_record_length()
        if self.subsequence_length is not None and self.subsequence_length < need:
            # a setting: refused before any data (a learning loop checks it before its excitation)
            raise ValueError(f"subsequence_length={self.subsequence_length} is too short for {why}: "
                             f"need at least {need}")
        check_choice(self.solver, "solver", SOLVERS)
        check_choice(self.pretraining, "pretraining", PRETRAININGS)
        check_choice(self.hessian, "hessian", HESSIANS)
        check_choice(self.narx_init, "narx_init", NARX_INITS)
        self._check_output_disturbance()
        check_choice(self.observer, "observer", OBSERVERS)
        check_random_state(self.random_state)
        check_int(self.verbose, "verbose", 0)
        if check_int(self.n_jobs, "n_jobs", allow_none=True) == 0:
            raise ValueError("n_jobs must be None or a non-zero int, got 0")
        if not (isinstance(self.plateau_tol, str) and self.plateau_tol == "auto") and self.plateau_tol is not None:
            check_positive(self.plateau_tol, "plateau_tol", allow_zero=True)
        check_flags(self, "early_stopping", "narx_linear", "narx_bilinear", "refine_decoder")
        check_positive(self.denoising, "denoising", allow_zero=True)
        check_positive(self.tol, "tol")
        for name in ("hidden", "narx_hidden"):
            try:
                widths = _widths(getattr(self, name))
            except TypeError:
                raise TypeError(f"{name} must be a sequence of layer widths, got {getattr(self, name)!r}") from None
            for w in widths:
                check_int(w, f"{name} entries", 1)

    def _build(self, n_features):
        """``(net_, stages_)``: the architecture and the training stages of the (checked)
        settings, for ``n_features`` encoder inputs; the one builder of fit and load."""
        if self.narx_bilinear and not self.n_inputs_:
            raise DataError("narx_bilinear=True needs inputs: its regressors are products of inputs and "
                            "features, and the data have no u")
        net = AutoencoderNARX(n_features, self.latent_dim, _widths(self.hidden),
                              _widths(self.narx_hidden), int(self.order), self.n_inputs_,
                              bool(self.narx_linear), bool(self.narx_bilinear))
        return net, self._stages()

    def _stages(self):
        return training_stages(self.training, int(self.loss_horizon), bool(self.refine_decoder),
                               int(self.refine_narx))

    _supports_records = True

    def _wants_outputs(self):
        return self.pretraining in MANIFOLDS

    def _min_record_length(self):
        longest = max(self._stages(), key=lambda s: s.loss_horizon)
        # the setting that asks for the longest horizon, as the user gave it
        setting = "refine_narx" if longest.name == "refine_narx" else "loss_horizon"
        n = int(self.order)
        return n + longest.loss_horizon + 1, f"order={n} and {setting}={getattr(self, setting)}"

    def _min_scored_length(self, horizon, n_channels=None, least=False):
        # first_defined(p) = order - 1 + p: the NARX's lags come first
        n = int(self.order)
        return n + horizon, f"order={n}"

    def _fit_features(self, X, U, X_val, U_val, residual, residual_val, lengths=None, lengths_val=None,
                      outputs=None):
        self.net_, self.stages_ = self._build(X.shape[1])
        net, n, N = self.net_, int(self.order), X.shape[0]
        need, why = self._min_record_length()
        given = [("data", lengths, N)] + ([("validation_data", lengths_val, X_val.shape[0])] if X_val is not None else [])
        for name, lens, total in given:
            for k, T in enumerate(lens or (total,)):
                if T < need:
                    where = name if lens is None else f"{name}[{k}]"
                    raise DataError(f"{where} has N={T} samples, too short for {why}: need at least {need}")
        if U is not None:
            scale = U.std(axis=0)
            if np.any(scale == 0):
                raise DataError(
                    f"u column(s) {np.flatnonzero(scale == 0).tolist()} are constant: a constant input "
                    "carries no information for identification; drop it"
                )
            self.u_mean_, self.u_scale_ = U.mean(axis=0), scale
        else:
            self.u_mean_, self.u_scale_ = np.zeros(0), np.ones(0)
        Us, Us_val = self._scale_u(U), self._scale_u(U_val)
        ae_blocks = pretrain_autoencoder(net, X, slow=self.pretraining == "slow", lengths=lengths)
        if self.pretraining in MANIFOLDS:
            # one embedding of every frame of every record, as given (the PCA's basis cannot
            # draw every frame, and its ringing overlaps frames that do not): no window is involved
            ae_blocks = fit_to_embedding(net, ae_blocks, X, manifold_embedding(outputs, net.latent_dim,
                                                                               verbose=int(self.verbose)))
        Z0 = net.encoder(net.layout.unpack(net.layout.pack(ae_blocks)), X.T)

        seeds = np.random.default_rng(self.random_state).integers(0, 2**32 - 1, size=int(self.n_restarts))
        data = (X, Us, residual, X_val, Us_val, residual_val, lengths, lengths_val)
        best = None
        scores, all_results = [], []
        for r, w, stages in self._restarts(seeds, ae_blocks, Z0, data):
            all_results += stages
            # the last stage's cost is the one restarts compete on: on validation data
            # when given (the monitor already evaluated it), else on the training data
            last = stages[-1]
            score = last.validation_cost if X_val is not None and np.isfinite(last.validation_cost) else last.fun
            scores.append(score)
            if best is None or score < best[0]:
                best = (score, w, stages)
            if stages[-1].interrupted:
                break  # Ctrl-C ends the whole fit, keeping the best restart so far
        _, self.params_, self.stage_results_ = best
        self.training_result_ = self.stage_results_[-1]
        self.restart_scores_ = np.array(scores)
        # Ctrl-C in any restart ends the fit, though the kept restart may be an earlier, finished one
        self.interrupted_ = any(r.interrupted for r in all_results)
        _warn_once(all_results, self.max_iter, validated=X_val is not None)
        terms = CostGraph(net, X, Us, residual, self.n_outputs_, "joint", lengths=lengths).evaluator("terms")
        vp, vr = terms(self.params_)
        self.V_P_, self.V_R_ = float(vp.ravel()[0]), float(vr.ravel()[0])

    def _graph(self, X, U, r, stage, w_fixed=None, free=None, X_input=None, stride=1, lengths=None):
        return CostGraph(self.net_, X, U, r, self.n_outputs_, stage.cost, stage.loss_horizon, w_fixed, free,
                         X_input, stride, lengths=lengths)

    def _restart(self, r, seed, n, ae_blocks, Z0, data, score_seed):
        """Train restart ``r`` of ``n`` from the NARX initialisation of ``seed``.

        ``score_seed``: the seed of subsequence training's scoring windows, the same
        for every restart.
        """
        net, Us = self.net_, data[1]
        rng = np.random.default_rng(int(seed))
        w0 = net.layout.pack({**ae_blocks, **init_narx(net, Z0, None if Us is None else Us.T, rng,
                                                           self.narx_init == "linear-first", data[6])})
        label = f"{self.training}" + (f" {r + 1}/{n}" if n > 1 else "")
        # a generator of its own, so the NARX initialisation is the same with and without
        X_in = None if not self.denoising else (
            data[0] + float(self.denoising) * np.random.default_rng([int(seed), 1]).standard_normal(data[0].shape))
        # and a third for the windows of subsequence training
        windows = (np.random.default_rng([int(seed), 2]), int(score_seed))
        return (r,) + self._train(w0, *data, label, X_in, windows)

    def _restarts(self, seeds, ae_blocks, Z0, data):
        """``(r, parameters, stage results)`` of every restart, in order.

        With more than one joblib worker (``n_jobs``, or an active
        ``joblib.parallel_config`` such as a dask cluster) the restarts run in
        parallel; each is deterministic, so the results equal the serial run's.
        """
        from joblib import Parallel, delayed, effective_n_jobs

        n = len(seeds)
        if n == 1 or effective_n_jobs(self.n_jobs) == 1:
            return (self._restart(r, seed, n, ae_blocks, Z0, data, seeds[0]) for r, seed in enumerate(seeds))
        # workers show no progress bars of their own (they would overwrite each other)
        quiet = clone(self).set_params(verbose=max(int(self.verbose) - 1, 0))
        for k, v in vars(self).items():
            if k.endswith("_"):
                setattr(quiet, k, v)
        jobs = (delayed(quiet._restart)(r, seed, n, ae_blocks, Z0, data, seeds[0]) for r, seed in enumerate(seeds))
        return Parallel(n_jobs=self.n_jobs, verbose=5 if self.verbose else 0)(jobs)

    def _train(self, w0, X, U, r, X_val, U_val, r_val, lengths, lengths_val, label, X_in=None, windows=None):
        """Run the training stages from ``w0``; returns the parameters and stage results.

        ``lengths``, ``lengths_val``: the records' lengths (None: one record);
        ``X_in``: the corrupted encoder inputs of a denoising auto-encoder (None: ``X``);
        ``windows``: the generator of subsequence training's windows and the seed of
        its scoring windows.
        """
        net = self.net_
        lay = net.layout
        w = np.array(w0)
        results = []
        for stage in self.stages_:
            free = None if stage.free is None else np.concatenate([lay.indices(p) for p in stage.free])
            if stage.refit_narx_output:
                w = self._refit_narx_output(w, X, U, lengths)
            validation = None
            if X_val is not None:
                vfun = self._graph(X_val, U_val, r_val, stage, w, free, lengths=lengths_val).evaluator("cost_terms")

                def validation(x, vfun=vfun):
                    J, vp = vfun(x)
                    return float(J.ravel()[0]), float(vp.ravel()[0])

            opts = dict(
                tol=float(self.tol), verbose=self.verbose, hessian=self.hessian, warn=False,
                patience=int(self.patience) if (self.early_stopping and X_val is not None) else None,
                plateau=self._plateau(X_val is not None),
                label=f"{label}:{stage.name}" if len(self.stages_) > 1 else label,
            )
            if self.subsequence_length is None:
                g = self._graph(X, U, r, stage, w, free, X_in, lengths=lengths)
                res = minimize(g.problem(validation), w[g.free], self.solver, max_iter=int(self.max_iter), **opts)
                w = g.full(res.x)
            else:
                w, res = self._train_windows(w, (X, U, r, X_in, lengths), stage, free, validation, windows, opts)
            res.stage = stage
            results.append(res)
            if res.interrupted:
                break
        return w, results

    def _train_windows(self, w, data, stage, free, validation, windows, opts):
        """One stage on random subsequences: rounds of ``resample_every`` iterations.

        ``windows``: the generator of the rounds' windows and the seed of the scoring
        windows. Returns the parameters and one TrainingResult for the whole stage
        (histories joined, iterations counted over the rounds).
        """
        X, U, r, X_in, lengths = data
        rng, score_seed = windows
        N, B = X.shape[0], int(self.n_subsequences)
        # as long as the shortest record at most, so that every record holds windows
        L = min(int(self.subsequence_length), min(lengths or (N,)))
        if lengths and L < int(self.subsequence_length):
            k = int(np.argmin(lengths))
            warn_external(f"subsequence_length={self.subsequence_length} is longer than data[{k}] "
                          f"({lengths[k]} samples): every window is {L} samples long, so that "
                          "each record holds windows", RuntimeWarning)
        max_iter, every = int(self.max_iter), int(self.resample_every)
        plateau = None if opts["plateau"] is None else PlateauRule(*opts["plateau"])
        opts = {**opts, "plateau": None, "patience": None}
        label = opts.pop("label")

        def graph(rng):
            # time-major: row t * B + b is time t of window b (CostGraph's stride)
            rows = (_window_starts(rng, N, L, B, lengths)[None, :] + np.arange(L)[:, None]).ravel()
            return self._graph(X[rows], None if U is None else U[rows], r[rows], stage, w, free,
                               None if X_in is None else X_in[rows], stride=B)

        # without validation data every round is scored on the same windows (drawn
        # alike for every restart), so the plateau rule and the restarts compare like
        # with like; a round's own windows change from round to round
        scoring = None if validation is not None else graph(np.random.default_rng([score_seed, 3])).evaluator("cost")
        rounds, done, best, stopped = [], 0, (np.inf, w, np.nan), False
        while True:
            g = graph(rng)
            res = minimize(g.problem(validation), w[g.free], self.solver, max_iter=min(every, max_iter - done),
                           label=f"{label} round {len(rounds) + 1}", **opts)
            w = g.full(res.x)
            done += res.nit
            rounds.append(res)
            score = res.validation_cost if validation is not None else float(scoring(res.x)[0].ravel()[0])
            if score < best[0]:
                best = (score, w, res.fun)
            if res.interrupted or res.recovered or done >= max_iter or res.nit == 0:
                break
            if plateau is not None and plateau.update(done, score):
                stopped = True
                break
        # with validation data the best round is kept, and its own cost is reported with
        # it; without, the last round's parameters and their cost on the scoring windows
        fun = score
        if validation is not None:
            w, fun = best[1], best[2]
        vcost = best[0] if validation is not None else np.nan
        return w, _join_rounds(rounds, g.free, w, fun, vcost, stopped, done >= max_iter, max_iter, plateau)

    def _fit_corrections(self, data):
        """The observer's gain first (the corrections are fitted on the predictions it starts), then the base class's."""
        self.observer_gain_ = None
        if self.observer == "scalar":
            self.observer_gain_ = self._observer_gain(data)
        super()._fit_corrections(data)

    def _observer_gain(self, data):
        """``k`` of ``observer="scalar"``: :func:`~sysid_deep.predictor.fit_gain` on the records of ``data``.

        The error is the squared 1..10-step prediction error of the PCA scores (the
        pixel error less the truncation residual, which no gain changes), each record
        rolled out on its own and the sums pooled; a record with fewer than two origins of
        the longest horizon is left out (the first origin's lags are the encoded frames
        whatever the gain), and the horizons end at what the longest record allows.
        """
        net, P, n = self.net_, self._blocks(), self.net_.order
        records = record_list(data)
        # the filter leaves the first n features as encoded, so the first origin, t = n - 1, is
        # the same for every gain: a record needs a second origin, t = n, for the gain to show
        longest = min(DISTURBANCE_HORIZONS, max(rec.N for rec in records) - n - 1)
        if longest < 1:
            raise DataError(f"observer='scalar' fits its gain on the prediction errors of data, which needs a record of "
                            f"more than order + 1 = {n + 1} samples; data has N={max(rec.N for rec in records)}")
        fits = []
        for rec in records:
            if rec.N - n - longest + 1 < 2:
                continue
            X, Us = self._to_features(rec), self._scale_u(rec.u)
            fits.append((net.encoder(P, X.T), None if Us is None else Us.T, X.T))
        return fit_gain(lambda Phi: net.step(P, Phi), lambda Z: net.decoder(P, Z), fits, n,
                        range(1, longest + 1))

    def _refit_narx_output(self, w, X, U, lengths=None):
        """``w`` with the NARX output layer refitted to the features of its encoder.

        The least squares runs on the hidden features of the NARX's own hidden layers
        in ``w``, so the refitted output layer is the best one for the network trained next.
        """
        net, lay = self.net_, self.net_.layout
        P = lay.unpack(w)
        last = net.narx.n_layers - 1
        hidden = {f"narx.{p}{k}": P[f"narx.{p}{k}"] for k in range(last) for p in "Wb"}
        refit = narx_output_layer(net, hidden, net.encoder(P, X.T), None if U is None else U.T,
                                  self.narx_init == "linear-first", lengths)
        return lay.pack({**P, **refit})

    def _plateau(self, on_validation):
        """``(window, tol)`` of the stopping rule for ``minimize``, or None when it is off."""
        tol = self.plateau_tol
        if isinstance(tol, str):
            tol = PLATEAU_TOL_VALIDATION if on_validation else PLATEAU_TOL_TRAINING
        return (int(self.plateau_window), float(tol)) if tol else None

    def _scale_u(self, U):
        return None if U is None else (U - self.u_mean_) / self.u_scale_

    # -- prediction -----------------------------------------------------------------
    def _blocks(self):
        return self.net_.layout.unpack(self.params_)

    def _features(self, P, X, Us):
        """The features predictions start from: the encoded ``X``, filtered with ``observer_gain_`` if set.

        ``Us``: the scaled inputs ``(nu, N)`` or None (time along columns, as ``Z``).
        """
        net = self.net_
        Z = net.encoder(P, X.T)
        if self.observer_gain_ is None:
            return Z
        return filtered(lambda Phi: net.step(P, Phi), Z, Us, net.order, self.observer_gain_)

    def _prediction_start(self, X, U):
        """The features every horizon's predictions of the record start from (filtered once, not once a horizon)."""
        Us = self._scale_u(U)
        return self._features(self._blocks(), X, None if Us is None else Us.T)

    def _predict_features(self, X, U, horizon, start=None):
        P, net = self._blocks(), self.net_
        Us = self._scale_u(U)
        Us = None if Us is None else Us.T
        Z = self._features(P, X, Us) if start is None else start
        if horizon == 0:
            return net.decoder(P, Z).T
        zp = rollout(lambda Phi: net.step(P, Phi), Z, Us, net.order, horizon)[-1]
        out = np.full_like(X, np.nan)
        out[net.order - 1 + horizon:] = net.decoder(P, zp).T
        return out

    def _simulate_features(self, X0, U0, U, M):
        P, net, n = self._blocks(), self.net_, self.net_.order
        # the observer filters the whole history given; without it the last n frames are all it reads
        Z = list(self._features(P, X0 if self.observer_gain_ is not None else X0[-n:],
                                None if U0 is None else self._scale_u(U0).T).T[-n:])
        Uall = None if U is None else self._scale_u(np.vstack([U0[-n:], U]))
        out = []
        for s in range(M):
            z_lags = [Z[-1 - k][:, None] for k in range(n)]
            # u at times t-1 .. t-n for the step to t = n + s (rows of Uall are times 0..)
            u_lags = None if Uall is None else [Uall[n + s - 1 - k][:, None] for k in range(n)]
            z = net.step(P, regressor(z_lags, u_lags))[:, 0]
            Z.append(z)
            out.append(z)
        return net.decoder(P, np.array(out).T).T

    def with_observer(self, data):
        """The model with ``observer="scalar"``, its gain fitted on ``data``, without training again.

        Training does not see the gain (it is fitted after the networks), so given the
        training data the copy is the model that ``fit`` with ``observer="scalar"``
        would have given, bit for bit. What is fitted after the gain, on the
        predictions it starts (the output disturbance coefficients and the shrinkage
        weights, for the settings that ask for them), is fitted again on ``data`` too.

        Parameters
        ----------
        data : IdData, MultiExperiment or sequence of IdData
            The record(s) the gain is fitted on; compatible with the training data.

        Returns
        -------
        DeepDynamicalModel
            A shallow copy with ``observer="scalar"`` and ``observer_gain_``; it shares
            the networks' parameters with this model, which is left as it was.

        Raises
        ------
        NotFittedError
            The model is not fitted.
        TypeError, DataError
            ``data`` is not a record of the system the model was identified on, or no
            record of it has more than ``order + 1`` samples.

        Examples
        --------
        >>> import sysid_deep as sd                                     # doctest: +SKIP
        >>> model = sd.identify(train, validation_data=val)             # doctest: +SKIP
        >>> sd.compare(test, model, model.with_observer(train))         # doctest: +SKIP
        """
        check_is_fitted(self)
        data = self._compatible_records(data)
        observed = copy.copy(self)
        observed.observer = "scalar"
        observed._fit_corrections(data)
        return observed

    def encode(self, data):
        """Encode every sample to its features ``z_t = g^-1(y_t)``.

        Parameters
        ----------
        data : IdData
            Outputs compatible with the training data.

        Returns
        -------
        ndarray, shape (N, latent_dim)
            The features of every sample.

        Raises
        ------
        NotFittedError
            The model is not fitted.
        TypeError, DataError
            ``data`` is not an :class:`~sysid_deep.IdData`, or does not match the
            training data.
        """
        check_is_fitted(self)
        data = self._check_compatible(data, "data")
        return self.net_.encoder(self._blocks(), self._to_features(data).T).T

    def decode(self, Z):
        """Decode features to outputs ``g(z)``.

        Parameters
        ----------
        Z : array_like, shape (K, latent_dim)
            Features, one row per sample.

        Returns
        -------
        ndarray, shape (K, ...)
            The outputs in the training data's shape (frames for image data).

        Raises
        ------
        NotFittedError
            The model is not fitted.
        DataError
            ``Z`` does not have shape ``(K, latent_dim)``.
        """
        check_is_fitted(self)
        Z = np.asarray(Z, dtype=float)
        if Z.ndim != 2 or Z.shape[1] != self.net_.latent_dim:
            raise DataError(f"Z must have shape (K, {self.net_.latent_dim}), got {Z.shape}")
        X = self.net_.decoder(self._blocks(), Z.T).T
        return self._from_features(X).reshape((Z.shape[0],) + self.output_shape_)

    # -- CasADi functions for users -------------------------------------------------
    def casadi_functions(self):
        """The trained networks as named ``casadi.Function`` objects (MX, one sample).

        The PCA projection is part of the encoder and decoder, so a user can embed them
        in an MPC or an estimator as they are.

        Returns
        -------
        dict
            ``"encoder"``: ``y`` (flattened outputs, ``(ny, 1)``) -> ``z``;
            ``"decoder"``: ``z`` -> ``y``;
            ``"predictor"``: ``(z_lags, u_lags)`` -> ``z_next``, with ``z_lags`` the
            stacked ``[z_{t-1}; ...; z_{t-n}]`` and ``u_lags`` ``[u_{t-1}; ...; u_{t-n}]``
            in physical units (the input scaling is inside);
            ``"one_step"``: ``(y_lags, u_lags)`` -> ``y_hat(t | t-1)``.

        Raises
        ------
        NotFittedError
            The model is not fitted.
        """
        check_is_fitted(self)
        net, P = self.net_, {k: ca.DM(v) for k, v in self._blocks().items()}
        n, m, nu, ny = net.order, net.latent_dim, self.n_inputs_, self.n_outputs_
        y = ca.MX.sym("y", ny)
        if self.pca_ is not None:
            V, mu = ca.DM(self.pca_.components_), ca.DM(self.pca_.mean_)
            to_x, from_x = (lambda v: ca.mtimes(V, v - mu)), (lambda x: ca.mtimes(V.T, x) + mu)
        else:
            to_x, from_x = (lambda v: v), (lambda x: x)
        enc = ca.Function("encoder", [y], [net.encoder(P, to_x(y))], ["y"], ["z"])
        z = ca.MX.sym("z", m)
        dec = ca.Function("decoder", [z], [from_x(net.decoder(P, z))], ["z"], ["y"])
        zl, ul = ca.MX.sym("z_lags", n * m), ca.MX.sym("u_lags", n * nu)
        z_lags = [zl[k * m : (k + 1) * m] for k in range(n)]
        u_lags = None
        if nu:
            mean, scale = ca.DM(self.u_mean_), ca.DM(self.u_scale_)
            u_lags = [(ul[k * nu : (k + 1) * nu] - mean) / scale for k in range(n)]
        pred = ca.Function("predictor", [zl, ul], [net.step(P, regressor(z_lags, u_lags))],
                           ["z_lags", "u_lags"], ["z_next"])
        yl = ca.MX.sym("y_lags", n * ny)
        zs = ca.vertcat(*[enc(yl[k * ny : (k + 1) * ny]) for k in range(n)])
        one = ca.Function("one_step", [yl, ul], [dec(pred(zs, ul))], ["y_lags", "u_lags"], ["y_next"])
        return {"encoder": enc, "decoder": dec, "predictor": pred, "one_step": one}

    def linearize(self, z0, u0=None, output="features"):
        """Linearise the NARX predictor around an operating point into a state-space model.

        The state is the stacked past features and inputs,
        ``xi_t = [z_t; ...; z_{t-n+1}; u_{t-1}; ...; u_{t-n+1}]``, the input ``u_t``,
        and the model is the first-order expansion (from the CasADi Jacobians of the
        trained ``predictor`` Function) in deviations from the operating point.

        Parameters
        ----------
        z0 : array_like, shape (latent_dim,) or (order, latent_dim)
            Operating point of the features: one value for every lag, or the lags
            ``z_t, ..., z_{t-n+1}`` (most recent first).
        u0 : array_like, shape (nu,) or (order, nu), optional
            Operating point of the inputs (default: the training mean), as ``z0``.
        output : {"features", "outputs"}
            ``y = z_t`` in feature space, or the outputs (pixels) through the decoder's
            Jacobian at ``z_t``.

        Returns
        -------
        control.StateSpace
            Discrete time, ``dt`` the training data's sample time; the inputs named
            as the training data's (``u_names``), the states ``z1[t], ..., u1[t-1], ...``
            and the feature outputs ``z1, z2, ...``.

        Raises
        ------
        NotFittedError
            The model is not fitted.
        ValueError
            ``output`` is not ``"features"`` or ``"outputs"``.
        DataError
            ``z0`` or ``u0`` has the wrong shape, or NaN or inf values.
        """
        import control

        check_is_fitted(self)
        if output not in ("features", "outputs"):
            raise ValueError(f"output must be 'features' or 'outputs', got {output!r}")
        n, m, nu = self.net_.order, self.net_.latent_dim, self.n_inputs_
        z0 = as_float_array(z0, "z0")
        z_lags = np.tile(z0, (n, 1)) if z0.shape == (m,) else z0
        if z_lags.shape != (n, m):
            raise DataError(f"z0 must have shape ({m},) or ({n}, {m}), got {z0.shape}")
        u0 = self.u_mean_ if u0 is None else as_float_array(u0, "u0")
        u_lags = np.tile(u0, (n, 1)) if u0.shape == (nu,) else u0
        if u_lags.shape != (n, nu):
            raise DataError(f"u0 must have shape ({nu},) or ({n}, {nu}), got {u0.shape}")
        f = self.casadi_functions()
        zl, ul = ca.MX.sym("zl", n * m), ca.MX.sym("ul", n * nu)
        out = f["predictor"](zl, ul)
        jac = ca.Function("predictor_jacobian", [zl, ul], [ca.jacobian(out, zl), ca.jacobian(out, ul)])
        Jz, Ju = (np.array(v) for v in jac(z_lags.ravel(), u_lags.ravel()))
        nx = n * m + (n - 1) * nu
        A, B = np.zeros((nx, nx)), np.zeros((nx, nu))
        A[:m, : n * m] = Jz
        A[:m, n * m :] = Ju[:, nu:]
        A[m : n * m, : (n - 1) * m] = np.eye((n - 1) * m)  # z lags shift down
        B[:m] = Ju[:, :nu]
        if n > 1 and nu:
            B[n * m : n * m + nu] = np.eye(nu)  # u_t becomes the newest stored input
            A[n * m + nu :, n * m : n * m + (n - 2) * nu] = np.eye((n - 2) * nu)
        C = np.zeros((m, nx))
        C[:, :m] = np.eye(m)
        if output == "outputs":
            z = ca.MX.sym("z", m)
            Jd = np.array(ca.Function("decoder_jacobian", [z], [ca.jacobian(f["decoder"](z), z)])(z_lags[0]))
            C = Jd @ C
        inputs, _ = self._signal_labels()
        features = [f"z{j + 1}" for j in range(m)]
        states = [f"{z}[t]" if k == 0 else f"{z}[t-{k}]" for k in range(n) for z in features]
        states += [f"{u}[t-{k}]" for k in range(1, n) for u in inputs]
        return control.StateSpace(A, B, C, np.zeros((C.shape[0], nu)), self.Ts_, inputs=inputs,
                                  states=states, outputs=features if output == "features" else None)

    def __sklearn_is_fitted__(self):
        return hasattr(self, "params_")

    @property
    def n_initial_(self):
        """Samples of history needed before a prediction: the fitted NARX order."""
        check_is_fitted(self)
        return self.net_.order

    # -- persistence ------------------------------------------------------------------
    _state_rebuilt = ("net_", "training_result_", "stage_results_", "stages_")

    def _get_state(self):
        arrays, attrs = super()._get_state()
        # the optimiser's history is kept; its iterate is params_ itself
        attrs["stage_results_"] = [
            {k: (v.tolist() if isinstance(v, np.ndarray) else v) for k, v in r.items() if k not in ("x", "stage")}
            for r in self.stage_results_
        ]
        return arrays, attrs

    def _expected_shapes(self):
        nu = self.n_inputs_
        return super()._expected_shapes() + [
            ("params_", self.params_, (self.net_.n_params,)),
            ("u_mean_", self.u_mean_, (nu,)), ("u_scale_", self.u_scale_, (nu,)),
        ]

    def _check_state(self):
        super()._check_state()
        k = self.observer_gain_
        if (self.observer is None) != (k is None):
            raise ValueError(f"observer={self.observer!r} but observer_gain_={k!r}")
        if k is not None and not (isinstance(k, float) and 0.0 <= k <= 1.0):
            raise ValueError(f"observer_gain_ must be a float in [0, 1], got {k!r}")

    def _set_state(self, arrays, attrs):
        stages = attrs.pop("stage_results_")
        # files written before n_initial_ became a property of net_ stored it
        attrs.pop("n_initial_", None)
        attrs["__kinds__"].pop("n_initial_", None)
        self.observer_gain_ = None  # files written before the observer existed
        super()._set_state(arrays, attrs)
        self._check_settings()
        self.net_, self.stages_ = self._build(self._feature_dim())
        self.stage_results_ = [TrainingResult(**r, stage=st) for r, st in zip(stages, self.stages_)]
        self.training_result_ = self.stage_results_[-1]


def _join_rounds(rounds, free, w, fun, vcost, stopped, exhausted, max_iter, plateau):
    """One TrainingResult for the rounds of subsequence training.

    A round that ends at its share of the iterations is the normal case, not a
    failure: only an interruption, a non-finite cost, or the whole ``max_iter``
    spent without reaching the plateau is reported. ``fun`` is the training cost of the
    round whose parameters ``w`` are returned.
    """
    history, offset = {k: [] for k in rounds[0].history}, 0
    for res in rounds:
        for k, v in res.history.items():
            history[k] += [x + offset for x in v] if k == "iteration" else list(v)
        offset += res.nit
    last = rounds[-1]
    notes = [n for res in rounds if res.interrupted or res.recovered for n in res.warnings]
    nit = sum(res.nit for res in rounds)
    if stopped:
        message = (f"stopped at the plateau: cost fell by less than {plateau.tol:g} in {plateau.window} "
                   f"iterations ({len(rounds)} rounds of random subsequences)")
    elif exhausted and not notes:
        message = f"max_iter={max_iter} iterations in {len(rounds)} rounds of random subsequences"
        notes.append(f"{last.solver} did not converge: {message}")
    else:
        message = f"{last.message} ({len(rounds)} rounds of random subsequences)"
    return TrainingResult(
        x=np.asarray(w)[free], fun=float(fun), success=not notes, status=last.status, message=message, nit=nit,
        nfev=sum(res.nfev for res in rounds), history=history, wall_time=sum(res.wall_time for res in rounds),
        solver=last.solver, stopped_early=stopped, interrupted=last.interrupted,
        recovered=any(res.recovered for res in rounds), validation_cost=float(vcost),
        warnings=notes,
    )


def _warn_once(results, max_iter, validated):
    """One ConvergenceWarning, at the caller's line, for every training run of a fit that
    ended short of convergence (restarts times stages would otherwise warn up to 8 times);
    ``validated``: the fit had validation data, and kept the parameters best on it."""
    bad = [r for r in results if r.warnings]
    if not bad:
        return
    first = bad[0].warnings[0]
    more = f" ({len(bad)} of {len(results)} training runs; the first: {first})" if len(results) > 1 else f": {first}"
    hint = (f"; raise max_iter (now {max_iter}) to train longer" if any(r.nit >= max_iter for r in bad) else "")
    warn_external(ConvergenceWarning(
        f"training ended before converging{more}; "
        + ("the parameters best on the validation data are kept" if validated else
           "the parameters it ended at are kept (with validation_data, the ones best on it would be)")
        + hint, bad[0].status))
