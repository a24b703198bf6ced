"""The paper's experiment in simulation: settings (:mod:`.config`), where everything lives
(:mod:`.layout`), the stages (:mod:`.runner`) and the report (:mod:`.report`)."""

from activegrasp.experiment.config import (
    ABLATIONS,
    PRIOR_WEIGHTS,
    SCALE_PRESETS,
    SCALES,
    TEST_OBJECTS_YCB,
    ExperimentConfig,
    ScaleConfig,
)
from activegrasp.experiment.runner import run_experiment

__all__ = ["ABLATIONS", "PRIOR_WEIGHTS", "SCALES", "SCALE_PRESETS", "TEST_OBJECTS_YCB", "ExperimentConfig", "ScaleConfig",
           "run_experiment"]
