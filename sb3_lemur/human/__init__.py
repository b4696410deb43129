"""Human teachers: a labelling web page served by the training run, several labellers at once, no waiting on them.

:class:`HumanTeacher` implements the :class:`~sb3_lemur.preferences.Teacher` protocol and queues queries instead of
blocking; :mod:`sb3_lemur.human.server` (Flask, the ``human`` extra) serves them, :mod:`sb3_lemur.human.clips` renders
them to video in a worker thread, :mod:`sb3_lemur.human.log` records who answered what, when and how fast.
"""

from sb3_lemur.human.settings import HumanConfig
from sb3_lemur.human.teacher import HumanTeacher

__all__ = ["HumanConfig", "HumanTeacher"]
