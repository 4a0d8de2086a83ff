"""Training: the loop ``train.py`` runs and everything around it.

* :mod:`~explore.training.loop`: :func:`train`, Double DQN with prioritized replay (collect,
  extend, sample, loss, step, priorities, target, log, evaluate);
* :mod:`~explore.training.learner`: the :class:`Learner` (networks, optimiser, exploration,
  buffer, counters), built, checkpointed and restored;
* :mod:`~explore.training.schedule`: when to evaluate and checkpoint, whole collector batches;
* :mod:`~explore.training.periodic_eval`: the greedy evaluation on held-out maps, ``best.pt``;
* :mod:`~explore.training.progress`: the progress bar and the scalar log;
* :mod:`~explore.training.signals`: a clean stop on SIGINT / SIGTERM;
* :mod:`~explore.training.resume`: a resumed run's config (its checkpoint's, plus the command
  line's changes);
* :mod:`~explore.training.checks`: the whole check of a command, before any file is written;
* :mod:`~explore.training.report`: how a run ends, and the command that comes next.
"""

from explore.training.checks import CheckTrainConfig, validate_training
from explore.training.loop import train
from explore.training.resume import resumed_config

__all__ = ["CheckTrainConfig", "resumed_config", "train", "validate_training"]
