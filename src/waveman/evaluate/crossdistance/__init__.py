"""Cross-distance evaluation on real recordings (mHomeGes layout): train near, test far.

:mod:`.data` (dataset, splits, input specs), :mod:`.jobs` (training jobs and their saved answers),
:mod:`.scoring`, :mod:`.report` and :mod:`.run` (the whole run from a
:class:`~waveman.evaluate.config.CrossDistanceConfig`).
"""

from .run import cross_distance

__all__ = ["cross_distance"]
