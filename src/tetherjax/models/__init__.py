"""Shipped models for the generic engine (:class:`tetherjax.Model`).

- :data:`note`: Onoda & Watanabe's equations (1)-(8) as a Model (four states), built
  from ``tetherjax._model.dynamics.vector_field`` and the closed-form steady state;
  ``tj.Params`` and the functions of ``tetherjax`` stay its fast path.
- :data:`note_newton`: the same equations with no declared structure (Newton
  equilibrium from a guess): the generic path's reference check against the fast path.
- :data:`reel`: the Note's system with a tension-controlling tether reel (a fifth,
  first-order actuator state); see :mod:`tetherjax.models.reel`.
- :func:`beads`: the flexible tether, n lumped-mass elastic segments with their own
  mass and drag (4n states); see :mod:`tetherjax.models.beads`.
"""

from .beads import beads as beads
from .note import note as note
from .note import note_newton as note_newton
from .reel import reel as reel
