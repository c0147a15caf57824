"""Tutorial: size a tether for the Note's 115-km case, and see what moves the answer.

Run it as a script (``python docs/tutorials/design_a_tether.py``); the docs build runs
it too.  Every printed number is computed here.
"""

import jax
import jax.numpy as jnp
import numpy as np

import tetherjax as tj

# 1. The Note's case is unstable: the density gradient is above the exact λ*.
p = tj.Params.paper()
print(f"λ = {p.lam:g} 1/m, exact λ* = {float(tj.lambda_crit(p)):.4e} 1/m -> stable: {bool(tj.is_stable(p))}")

# 2. The stiffness that makes it marginally stable, with its sensitivities (implicit
#    function theorem through the boundary, one jax.grad).
boundary = tj.find_boundary(p, "ea_m", 1.0, 1e4)
grads = jax.grad(lambda q: tj.find_boundary(q, "ea_m", 1.0, 1e4).value)(p)
ea_star = float(boundary.value)
print(f"EA/m* = {ea_star:.6g} N/kg (stable {'below' if bool(boundary.stable_below) else 'above'})")
for field in ("lam", "rho_cds_m", "l0"):
    value = float(getattr(p, field))
    elasticity = float(getattr(grads, field)) * value / ea_star
    print(f"  d ln EA/m* / d ln {field:<9} = {elasticity:+.4f}")

# 3. A 20 % margin in stiffness: how much growth rate is left at the design point?
design = p.replace(ea_m=1.2 * ea_star)
print(f"at 1.2 EA/m*: growth rate {float(tj.growth_rate(design)):.3e} 1/s, "
      f"λ*/λ = {float(tj.lambda_crit(design)) / p.lam:.3f}")

# 4. The same question over a range of gradients, one batched solve.
lams = jnp.geomspace(5e-5, 3e-4, 6)
curve = tj.boundary_curve(p, x="lam", y="ea_m", x_values=lams, y_lo=1.0, y_hi=1e4)
for lam, ea in zip(np.asarray(curve.x), np.asarray(curve.y)):
    print(f"  λ = {lam:.2e} 1/m needs EA/m > {ea:7.2f} N/kg")
