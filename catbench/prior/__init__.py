"""Stage 4: the learned traffic prior P(Y^Op | X), a goal-based multimodal forecaster trained on the train split.

Public API: `TrafficPrior` (`predict`, `predict_batch`, `predict_conditional`, `log_likelihood`, `forecast_batch`),
`Request`, `Forecast`, `load_default_prior()` (the shipped weights, `assets/prior/prior.pt`), and the reference
predictors in `catbench.prior.reference`.
"""

from catbench.prior.config import PriorConfig, TrainConfig, default_config, default_train_config
from catbench.prior.predictor import Forecast, Request, TrafficPrior, default_weights_path, load_default_prior

__all__ = [
    "Forecast",
    "PriorConfig",
    "Request",
    "TrafficPrior",
    "TrainConfig",
    "default_config",
    "default_train_config",
    "default_weights_path",
    "load_default_prior",
]
