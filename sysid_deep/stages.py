"""Training stages of the deep model, as data.

:class:`~sysid_deep.DeepDynamicalModel` trains in one to three stages that follow
each other from the parameters the previous one returned. What each stage does is
a :class:`TrainingStage`; :func:`training_stages` builds the list from the model's
settings once, the model runs it, every
:class:`~sysid_deep.optimizers.TrainingResult` of the model carries its stage, and
:func:`sysid_deep.plot.history` names the stages from it.
"""

from dataclasses import dataclass

__all__ = ["TrainingStage", "training_stages"]


@dataclass(frozen=True)
class TrainingStage:
    """One training stage of the deep model.

    A frozen dataclass: each parameter is the attribute of the same name.

    Parameters
    ----------
    name : str
        ``"joint"``, ``"reconstruction"``, ``"prediction"``, ``"refine_narx"`` or ``"refine"``.
    cost : {"joint", "reconstruction", "prediction", "features"}
        The cost minimised (``objectives.CostGraph``'s kind): ``V_R + V_P``, ``V_R``,
        ``V_P`` or the feature-space prediction cost ``V_F``.
    loss_horizon : int
        Steps of the prediction loss (1 is the paper's one-step ``V_P``).
    free : tuple of str or None
        Prefixes of the parameter blocks trained (``"enc."``, ``"dec."``,
        ``"narx."``); None trains every parameter.
    refit_narx_output : bool
        Before the stage, re-initialise the NARX output layer by least squares on the
        features of the current encoder, through the NARX's own hidden layers (as at
        the start of training).
    """

    name: str
    cost: str
    loss_horizon: int
    free: tuple = None
    refit_narx_output: bool = False


def training_stages(training, loss_horizon, refine_decoder, refine_narx=0):
    """The stages of a deep model's training, from its (validated) settings.

    ``training="joint"``: one stage on ``V_R + V_P`` over every parameter, with the
    ``loss_horizon``-step prediction loss. ``"separate"``: the auto-encoder on
    ``V_R``, then the NARX on ``V_P`` (its output layer refitted to the trained
    features first). ``refine_decoder`` adds a last stage: the decoder alone on the
    paper's one-step ``V_R + V_P``. ``refine_narx > 0`` adds a stage before it: the
    NARX alone on the ``refine_narx``-step feature prediction error (``V_F``), the
    encoder and decoder held.

    Parameters
    ----------
    training : {"joint", "separate"}
        The deep model's ``training``.
    loss_horizon : int
        Steps of the prediction loss of the stage that trains the NARX.
    refine_decoder : bool
        Whether the decoder is refitted last.
    refine_narx : int, default 0
        Steps of the prediction loss of a NARX refit after training (0: none).

    Returns
    -------
    list of TrainingStage
        The stages, in the order they run.
    """
    if training == "joint":
        stages = [TrainingStage("joint", "joint", loss_horizon)]
    else:
        stages = [TrainingStage("reconstruction", "reconstruction", 1, ("enc.", "dec.")),
                  TrainingStage("prediction", "prediction", loss_horizon, ("narx.",), refit_narx_output=True)]
    if refine_narx:
        stages.append(TrainingStage("refine_narx", "features", refine_narx, ("narx.",)))
    if refine_decoder:
        stages.append(TrainingStage("refine", "joint", 1, ("dec.",)))
    return stages
