"""The paper's two experiments: their settings, the variants run, the published numbers.

Wahlström, Schön and Deisenroth report two experiments (a pendulum and a moving
tile, both 51x51 frames). This module is the one owner of what the package knows
about them: the settings of each experiment (:data:`EXPERIMENTS`), the methods a
reproduction runs (:data:`VARIANTS`), the paper's curve names (:data:`PAPER_TO_METHOD`)
and its published numbers, shipped in ``resources/published_results.json``
(:func:`published_results` for an experiment's whole record, :func:`published_fit`
for its FIT_p curves alone).
"""

import json
from importlib import resources

__all__ = ["EXPERIMENTS", "VARIANTS", "DEEP_VARIANTS", "SUBSPACE_VARIANTS", "VARIANT_NOTES", "PAPER_TO_METHOD", "HORIZONS",
           "published_results", "published_fit"]

#: The paper's settings of each experiment (its Results section).
EXPERIMENTS = {
    "pendulum": {
        "simulator": "pendulum", "n_frames": 400, "paper_key": "exp1_pendulum",
        "model": {"order": 2, "latent_dim": 2, "hidden": (25, 12, 6), "narx_hidden": (4,), "pca_components": 50},
    },
    "tile": {
        "simulator": "moving_tile", "n_frames": 601, "paper_key": "exp2_tile",
        "model": {"order": 2, "latent_dim": 2, "hidden": (25, 12, 8), "narx_hidden": (5,), "pca_components": 50},
    },
}

#: The paper's curve name -> the package's method name.
#: The paper's subspace baseline is MATLAB's plain N4SID, so it is set beside ``n4sid_paper``
#: (no output disturbance model), not beside the defaults' corrected ``n4sid``.
PAPER_TO_METHOD = {"joint": "joint", "separate": "separate", "naive_previous_frame": "naive",
                   "linear_subspace_id": "n4sid_paper"}

#: The horizons p of the paper's FIT_p curves.
HORIZONS = list(range(9))

#: The methods of a reproduction: label -> (identify method, options beyond the experiment's).
#:
#: "joint" and "separate" use the package's defaults (slow-feature pre-training, 4-step
#: loss, the output disturbance model); the "_paper" variants are the paper's exact recipe
#: (PCA pre-training, one-step V_P, no output disturbance model: the paper has none), which
#: carries Table 1.
VARIANTS = {
    "joint": ("joint", {}),
    "separate": ("separate", {}),
    "joint_paper": ("joint", {"pretraining": "pca", "loss_horizon": 1, "output_disturbance": None}),
    "separate_paper": ("separate", {"pretraining": "pca", "loss_horizon": 1, "output_disturbance": None}),
    "n4sid": ("n4sid", {}),
    "n4sid_paper": ("n4sid", {"output_disturbance": None}),
    "naive": ("naive", {}),
}
#: The variants that are deep models.
DEEP_VARIANTS = ("joint", "separate", "joint_paper", "separate_paper")
#: The variants that are subspace models (with costs V_P and V_R, as the deep ones).
SUBSPACE_VARIANTS = ("n4sid", "n4sid_paper")
#: what each variant is, for the printed summary of a reproduction
VARIANT_NOTES = {
    "joint": ("this package's defaults (slow-feature pre-training, 1..4-step loss, the output disturbance "
              "model), trained jointly"),
    "separate": "the same defaults, auto-encoder first, then the predictor",
    "joint_paper": "our run of the paper's exact recipe (PCA pre-training, one-step V_P, no correction), jointly",
    "separate_paper": "our run of the paper's exact recipe, separately",
    "n4sid": ("linear subspace identification on 10 PCA scores (order from the singular values), with the "
              "same output disturbance model as the defaults"),
    "n4sid_paper": "the same without the output disturbance model, as the paper's (MATLAB's) N4SID",
    "naive": "the previous frame, yhat(t | t-p) = y(t-p)",
}


def published_results(experiment=None):
    """The paper's Table 1 and plotted curves (shipped with the package).

    Parameters
    ----------
    experiment : {"pendulum", "tile"}, optional
        One experiment's numbers; all of them (the whole file) when None.

    Returns
    -------
    dict
        The experiment's record of ``published_results.json`` (the whole file when
        ``experiment`` is None).

    Raises
    ------
    ValueError
        ``experiment`` is not one of the paper's experiments.
    """
    text = resources.files("sysid_deep").joinpath("resources", "published_results.json").read_text()
    allres = json.loads(text)
    if experiment is None:
        return allres
    if experiment not in EXPERIMENTS:
        raise ValueError(f"experiment must be one of {sorted(EXPERIMENTS)}, got {experiment!r}")
    return allres[EXPERIMENTS[experiment]["paper_key"]]


def published_fit(experiment):
    """The paper's FIT_p values (p = 0..8) for ``"pendulum"`` or ``"tile"``.

    Parameters
    ----------
    experiment : {"pendulum", "tile"}
        The experiment.

    Returns
    -------
    dict of str -> list of float
        Keyed by the paper's curve names (``"joint"``, ``"separate"``,
        ``"naive_previous_frame"``, ``"linear_subspace_id"``); see :data:`PAPER_TO_METHOD`.

    Raises
    ------
    ValueError
        ``experiment`` is not one of the paper's experiments.
    """
    return dict(published_results(experiment)["fit_percent_by_horizon_p0_to_p8"])
