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

Examples:
    >>> import tetherjax as tj
    >>> tj.models.reel.names
    ('lam', 'ea_m', 'rho_cds_m', 'radius', 'omega', 'omega_earth', 'l0', 'k_l', 'k_v', 'tau')
    >>> p = tj.models.reel.params(lam=1.5e-4, k_v=100.0)   # the Note's unstable case, reel damping on
    >>> print(bool(tj.models.reel.is_stable(p)), bool(tj.is_stable(tj.Params.paper())))
    True False
"""

from .beads import beads as beads
from .note import note as note
from .note import note_newton as note_newton
from .reel import reel as reel
