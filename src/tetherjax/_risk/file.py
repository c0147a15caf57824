"""Risk files: an uncertainty analysis described in TOML (schema: ``tetherjax risk --schema``).

    name = "paper-lambda-lognormal"
    samples = 1000000
    seed = 0
    method = "mc"                       # or "importance"
    interval = "wilson"                 # or "clopper-pearson" (Monte Carlo)
    [fixed]                             # Params fields (or System inputs, with [system])
    rho_cds_m = 2e-9
    [inputs.lam]                        # one table per uncertain input, in order
    distribution = "lognormal"          # uniform | normal | lognormal | truncated_normal | samples
    median = 2e-5                       # lognormal: mu, sigma  or  median, gsd
    gsd = 1.2
    [design]                            # optional: smallest value with upper bound <= target
    name = "ea_m"
    target = 1e-3
    lo = 5.0
    hi = 500.0

Physical inputs: a ``[system]`` table (keyword arguments of ``System.note``, e.g.
``altitude``) and an ``[atmosphere]`` table (``model = "msis"`` with ``preset`` or f107,
f107a, ap, ...; or ``model = "exponential"`` with rho0, scale_height, h0, or
``note = true``).  Every mistake raises :class:`RiskFileError` naming the file and key.
"""

from __future__ import annotations

import contextlib

import dataclasses
import re
from pathlib import Path
from typing import Any

import numpy as np

from .._files.reader import Checker, kind, read_toml
from .distributions import DISTRIBUTIONS, LogNormal, RiskInputError

TOP_KEYS = ("name", "description", "samples", "seed", "method", "interval", "confidence",
            "chunk_size", "keep", "correlation", "fixed", "inputs", "system",
            "atmosphere", "design", "curve")
DESIGN_KEYS = ("name", "target", "lo", "hi", "rtol", "bandwidth")
CURVE_KEYS = ("values", "start", "stop", "num")
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9._-]*")
DIST_KEYS = {
    "uniform": ("low", "high"),
    "normal": ("mean", "std"),
    "lognormal": ("mu", "sigma", "median", "gsd"),
    "truncated_normal": ("mean", "std", "low", "high"),
    "samples": ("values",),
}


MAX_SAMPLES = 2**62
"""Most samples (and the largest ``chunk_size``): sample indices are 64-bit integers."""

MAX_SEED = 2**63 - 1
"""Largest ``seed``: ``jax.random.key`` takes a 64-bit signed integer."""


class RiskFileError(ValueError):
    """A risk file that cannot be run; the message names the file and the key.

    Examples:
        >>> import pathlib, tempfile
        >>> import tetherjax as tj
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "r.toml"
        >>> _ = path.write_text('name = "r"\\nsamples = 1000\\n[inputs.lamda]\\ndistribution = "uniform"\\n'
        ...                     'low = 1e-5\\nhigh = 3e-5\\n')
        >>> try:
        ...     tj.run_risk_file(path, path.parent, quiet=True)
        ... except tj.RiskFileError as exc:
        ...     print(str(exc).split(": ", 1)[1])
        ...
        unknown uncertain input 'lamda'; allowed: lam, ea_m, rho_cds_m, radius, omega, omega_earth, l0
    """


@dataclasses.dataclass
class RiskSpec:
    name: str
    description: str
    samples: int
    seed: int
    method: str
    confidence: float
    chunk_size: int | None
    keep: int
    distributions: dict[str, Any]
    correlation: Any
    fixed: dict[str, float]
    system: Any
    atmosphere: Any
    design: dict[str, Any] | None
    curve: np.ndarray | None
    text: str
    interval: str = "wilson"


def _distribution(c: Checker, name: str, table: Any):
    key = f"inputs.{name}"
    t = dict(c.table(table, key))
    kind = t.pop("distribution", None)
    if kind is None:
        raise c.error(f"{key}.distribution", f"missing: one of {', '.join(DISTRIBUTIONS)}")
    kind = c.string(kind, f"{key}.distribution", tuple(DISTRIBUTIONS))
    c.keys(t, key, DIST_KEYS[kind])
    try:
        if kind == "samples":
            values = t.get("values")
            if not isinstance(values, list) or not values:
                raise c.error(f"{key}.values", "must be a non-empty array of numbers (at least one sample)")
            return DISTRIBUTIONS[kind]([c.number(v, f"{key}.values[{i}]")
                                        for i, v in enumerate(values)])
        args = {k: c.number(v, f"{key}.{k}") for k, v in t.items()}
        if kind == "lognormal" and ("median" in args or "gsd" in args):
            if set(args) != {"median", "gsd"}:
                raise c.error(key, "give mu and sigma, or median and gsd")
            return LogNormal.from_median(args["median"], args["gsd"])
        need = [k for k in DIST_KEYS[kind] if k not in args
                and not (kind == "truncated_normal" and k in ("low", "high"))
                and not (kind == "lognormal" and k in ("median", "gsd"))]
        if need:
            raise c.error(key, f"missing {', '.join(need)}")
        return DISTRIBUTIONS[kind](**args)
    except RiskInputError as exc:
        raise c.error(key, str(exc)) from None


ATMOSPHERE_MODELS = ("msis", "exponential")


def _atmosphere(c: Checker, table: Any):
    from .._physics.atmosphere import ExponentialAtmosphere
    from .._physics.msis import MSISAtmosphere

    t = dict(c.table(table, "atmosphere"))
    model = c.string(t.pop("model", "msis"), "atmosphere.model", ATMOSPHERE_MODELS)
    try:
        if model == "msis":
            preset = t.pop("preset", None)
            if preset is not None:
                preset = c.string(preset, "atmosphere.preset")
            tabulate = c.boolean(t.pop("tabulate", False), "atmosphere.tabulate")
            levels = t.pop("f107_levels", None)
            kw: dict[str, Any] = {}
            for k, v in t.items():
                if k == "orbit_average":
                    kw[k] = c.boolean(v, f"atmosphere.{k}")
                elif k == "date":
                    kw[k] = c.date(v, "atmosphere.date")
                else:
                    kw[k] = c.number(v, f"atmosphere.{k}")
            atm = MSISAtmosphere.from_preset(preset, **kw) if preset is not None \
                else MSISAtmosphere(**kw)
            if not tabulate:
                if levels is not None:
                    raise c.error("atmosphere.f107_levels", "needs tabulate = true")
                return atm
            # The traceable NRLMSIS table (F10.7 levels: f107 becomes an input, with the
            # 81-day mean equal to it and Ap fixed).
            if levels is not None:
                if not isinstance(levels, list) or len(levels) < 2:
                    raise c.error("atmosphere.f107_levels", f"must be an array of at least two "
                                  f"numbers, got {kind(levels)}")
                levels = [c.number(v, f"atmosphere.f107_levels[{i}]") for i, v in enumerate(levels)]
                return atm.tabulate(f107=np.asarray(levels))
            return atm.tabulate()
        if c.boolean(t.pop("note", False), "atmosphere.note"):
            if t:
                raise c.error("atmosphere", "note = true takes no other keys")
            return ExponentialAtmosphere.note()
        return ExponentialAtmosphere(**{k: c.number(v, f"atmosphere.{k}") for k, v in t.items()})
    except (TypeError, ValueError) as exc:
        if isinstance(exc, RiskFileError):
            raise
        raise c.error("atmosphere", str(exc)) from None


def _system(c: Checker, table: Any):
    from .._physics.system import System

    t = c.table(table, "system")
    try:
        return System.note(**{k: c.number(v, f"system.{k}") for k, v in t.items()})
    except (TypeError, ValueError) as exc:
        if isinstance(exc, RiskFileError):
            raise
        raise c.error("system", str(exc)) from None


def _curve(c: Checker, table: Any) -> np.ndarray:
    t = c.table(table, "curve")
    c.keys(t, "curve", CURVE_KEYS)
    if "values" in t:
        if not isinstance(t["values"], list):
            raise c.error("curve.values", f"must be an array of numbers, got {kind(t['values'])}")
        vals = np.asarray([c.number(v, f"curve.values[{i}]") for i, v in enumerate(t["values"])])
    else:
        missing = [k for k in ("start", "stop") if k not in t]
        if missing:
            raise c.error("curve", f"missing {', '.join(missing)} (give values, or start, stop, num)")
        start, stop = c.number(t["start"], "curve.start"), c.number(t["stop"], "curve.stop")
        num = c.integer(t.get("num", 9), "curve.num", 2, 200)
        if not 0 < start < stop:
            raise c.error("curve", f"need 0 < start < stop, got start = {start!r}, stop = {stop!r}")
        vals = np.geomspace(start, stop, num)
    if vals.size < 2 or np.any(vals <= 0):
        raise c.error("curve.values", "need at least two positive values")
    return np.sort(vals)


def _design(c: Checker, table: Any) -> dict[str, Any]:
    design = dict(c.table(table, "design"))
    c.keys(design, "design", DESIGN_KEYS)
    for k in ("name", "target", "lo", "hi"):
        if k not in design:
            raise c.error(f"design.{k}", "missing")
    c.string(design["name"], "design.name")
    for k in ("target", "lo", "hi", "rtol", "bandwidth"):
        if k in design:
            design[k] = c.number(design[k], f"design.{k}")
    return design


def load_risk_file(path: str | Path) -> RiskSpec:
    """Parse and check a risk file (without running it): read by the one strict reader
    of input files (:mod:`tetherjax._files.reader`), every mistake a one-line
    :class:`RiskFileError` naming the file and the key."""
    path = Path(path)
    text, data = read_toml(path, RiskFileError, "risk files")
    c = Checker(path, RiskFileError)
    c.keys(data, "", TOP_KEYS)
    name = c.string(data.get("name", path.stem), "name")
    if not NAME_PATTERN.fullmatch(name):
        raise c.error("name", f"{name!r} must be letters, digits, '.', '_' or '-'")
    description = c.string(data.get("description", ""), "description")
    samples = c.integer(data.get("samples", 10**6), "samples", 1, MAX_SAMPLES, whole_floats=True)
    seed = c.integer(data.get("seed", 0), "seed", 0, MAX_SEED)
    method = c.string(data.get("method", "mc"), "method", ("mc", "importance"))
    interval = c.string(data.get("interval", "wilson"), "interval", ("wilson", "clopper-pearson"))
    if interval != "wilson" and method != "mc":
        raise c.error("interval", f"{interval!r} is for method = 'mc' (importance "
                      "sampling has the normal-approximation interval)")
    confidence = c.number(data.get("confidence", 0.95), "confidence")
    if not 0 < confidence < 1:
        raise c.error("confidence", f"{confidence!r} must be in (0, 1)")
    chunk = None
    if "chunk_size" in data:
        chunk = c.integer(data["chunk_size"], "chunk_size", 1, MAX_SAMPLES, whole_floats=True)
    keep = c.integer(data.get("keep", 100_000), "keep", 0, MAX_SAMPLES, whole_floats=True)
    corr = c.matrix(data["correlation"], "correlation") if "correlation" in data else None
    inputs = c.table(data.get("inputs", {}), "inputs")
    if not inputs:
        raise c.error("inputs", "give at least one uncertain input ([inputs.NAME] table)")
    dists = {k: _distribution(c, k, v) for k, v in inputs.items()}
    if corr is not None and len(corr) != len(dists):
        raise c.error("correlation", f"is {len(corr)} × {len(corr)}; need {len(dists)} × "
                      f"{len(dists)} for the uncertain inputs in order ({', '.join(dists)})")
    fixed = {k: c.number(v, f"fixed.{k}") for k, v in c.table(data.get("fixed", {}), "fixed").items()}
    has_sys, has_atm = "system" in data, "atmosphere" in data
    if has_sys != has_atm:
        raise c.error("system" if has_atm else "atmosphere",
                      "physical inputs need both a [system] and an [atmosphere] table")
    system = _system(c, data["system"]) if has_sys else None
    atmosphere = _atmosphere(c, data["atmosphere"]) if has_atm else None
    design = _design(c, data["design"]) if "design" in data else None
    curve = _curve(c, data["curve"]) if "curve" in data else None
    return RiskSpec(name=name, description=description,
                    samples=samples, seed=seed, method=method, confidence=confidence,
                    chunk_size=chunk, keep=keep, distributions=dists, correlation=corr,
                    fixed=fixed, system=system, atmosphere=atmosphere, design=design,
                    curve=curve, text=text, interval=interval)


@dataclasses.dataclass
class RiskRun:
    spec: RiskSpec
    risk: Any
    design: Any
    curve: dict[str, np.ndarray] | None
    dataset: Any
    paths: list[Path]


def run_risk_file(path: str | Path, out_dir: str | Path = "results", *,
                  samples: int | None = None, plots: bool = True,
                  quiet: bool = False, client: Any = None) -> RiskRun:
    """Run a risk file: P(unstable) with its interval and margin histogram, the
    design search and the P-against-design-input curve where asked; writes
    ``OUT/NAME.nc`` and PNGs ``OUT/NAME-margin.png`` (and ``OUT/NAME-design.png``).
    On a terminal each stage shows what it is doing and for how long, and the curve
    a bar over its points; ``quiet=True`` shows nothing.

    Args:
        path: the risk file (TOML; its schema: ``tetherjax risk --schema``).
        out_dir: folder for ``NAME.nc`` and the PNGs.
        samples: override the file's sample count.
        plots: write the PNGs.
        quiet: no progress on the terminal.
        client: a Dask cluster for the probability and the curve's points (as for
            :func:`tetherjax.risk`: a ``distributed.Client``, an address or
            ``"local:N"``, connected once for the whole file); the same bits.

    Returns:
        ``RiskRun``: the :class:`Risk`, the :class:`Design` (or None) and the ``paths``
            written.

    Raises:
        RiskFileError: a bad file, one line naming it and the key.

    Examples:
        >>> import pathlib, tempfile
        >>> import tetherjax as tj
        >>> folder = pathlib.Path(tempfile.mkdtemp())
        >>> _ = (folder / "r.toml").write_text('name = "r"\\nsamples = 20000\\n[inputs.lam]\\n'
        ...                                    'distribution = "uniform"\\nlow = 1e-5\\nhigh = 3e-5\\n')
        >>> run = tj.run_risk_file(folder / "r.toml", folder, plots=False, quiet=True)
        >>> print(f"P = {run.risk.probability:.3f}", [p.name for p in run.paths])
        P = 0.398 ['r.nc']
    """
    import jax

    from .._output.progress import Progress

    from .design import search
    from .estimators import design_point, run
    from .problem import make_problem
    from .sampling import DEFAULT_CHUNK

    spec = load_risk_file(path)
    path = Path(path)
    _check_output_names(spec, path, Path(out_dir))
    n = int(samples or spec.samples)
    key = jax.random.key(spec.seed)
    progress = Progress(f"risk {spec.name}", quiet=quiet)
    stack = contextlib.ExitStack()
    if client is not None:
        from .._cluster.client import check_client, session

        check_client(client)
        client = stack.enter_context(session(client, quiet))
    try:
        problem = make_problem(spec.distributions, spec.fixed, spec.correlation,
                               spec.system, spec.atmosphere)
        chunk = int(spec.chunk_size or DEFAULT_CHUNK)
        shift = None
        if spec.method == "importance":
            with progress.stage("searching the design point (HL-RF)"):
                shift, _ = design_point(problem)
        with progress.stage(f"classifying {n:,} samples (compiling first)"):
            r = run(problem, samples=n, key=key, method=spec.method,
                    confidence=spec.confidence, chunk_size=chunk, keep=spec.keep, shift=shift,
                    interval=spec.interval, client=client)
        design = None
        curve = None
        curve_values = spec.curve
        if spec.design is not None:
            d = spec.design
            with progress.stage(f"searching {d['name']} for P <= {d['target']:g} "
                                f"({n:,} samples per evaluation)"):
                design = search(problem, d["name"], d["target"], d["lo"], d["hi"], samples=n,
                                key=key, confidence=spec.confidence,
                                rtol=d.get("rtol", 1e-3), method=spec.method, shift=shift,
                                interval=spec.interval,
                                **({"bandwidth": d["bandwidth"]} if "bandwidth" in d else {}))
            if curve_values is None:  # around the answer, inside the bracket
                curve_values = np.geomspace(max(d["lo"], design.value / 2.0),
                                            min(d["hi"], design.value * 2.0), 11)
        if curve_values is not None:
            cname = spec.design["name"] if spec.design else None
            if cname is None:
                raise RiskFileError(f"{path}: curve: needs a [design] table naming the input")
            rows = [run(problem.with_values({cname: float(v)}), samples=n, key=key,
                        method=spec.method, confidence=spec.confidence, chunk_size=chunk,
                        keep=0, shift=shift, interval=spec.interval, client=client)
                    for v in progress.bar(curve_values, f"P against {cname}", unit="pt")]
            curve = {"values": np.asarray(curve_values),
                     "probability": np.array([x.probability for x in rows]),
                     "low": np.array([x.interval[0] for x in rows]),
                     "high": np.array([x.interval[1] for x in rows])}
    except RiskInputError as exc:
        raise RiskFileError(f"{path}: {exc}") from None
    finally:
        stack.close()
    ds = to_dataset(spec, r, design, curve)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    with progress.stage(f"writing {out / spec.name}.nc" + (" and the figures" if plots else "")):
        paths = [write_netcdf(ds, out / f"{spec.name}.nc")]
        if plots:
            from .plots import plot_design_curve, plot_margin

            paths.append(out / f"{spec.name}-margin.png")
            plot_margin(r, path=paths[-1], title=spec.name)
            if curve is not None:
                paths.append(out / f"{spec.name}-design.png")
                plot_design_curve(curve, design, spec.design, path=paths[-1], title=spec.name,
                                  confidence=spec.confidence, samples=n)
    return RiskRun(spec, r, design, curve, ds, paths)


def _check_output_names(spec: RiskSpec, path: Path, out: Path) -> None:
    """Refuse names too long for the file system (the outputs' and their
    temporaries') before anything is computed (issue 27)."""
    from .._output.atomic import check_names, check_output_names

    check_names([out], "-o/--output")
    check_output_names([out / f"{spec.name}{tail}" for tail in (".nc", "-margin.png", "-design.png")],
                       f"{path}: name")


def to_dataset(spec: RiskSpec, r, design, curve):
    """The run as an :class:`xarray.Dataset` (margin samples, histogram, curve)."""
    import xarray as xr

    from .. import __version__

    edges = r.histogram_edges
    centres = 0.5 * (edges[1:] + edges[:-1])
    data = {
        "margin": (("sample",), r.margin, {"long_name": "stability margin λ*/λ",
                                           "units": "1"}),
        "histogram": (("log10_margin",), r.histogram[1:-2],
                      {"long_name": "fraction of samples per bin of log10(λ*/λ)"}),
    }
    coords = {"log10_margin": ("log10_margin", centres), "sample": np.arange(r.margin.size)}
    if curve is not None:
        coords["design_value"] = ("design_value", curve["values"])
        for k, lname in (("probability", "P(unstable)"), ("low", "interval low"),
                         ("high", "interval high")):
            data[f"curve_{k}"] = (("design_value",), curve[k], {"long_name": lname})
    attrs = {
        "name": spec.name, "description": spec.description,
        "probability": r.probability, "interval_low": r.interval[0],
        "interval_high": r.interval[1], "interval_method": r.interval_method,
        "confidence": r.confidence, "samples": r.samples, "method": r.method,
        "no_steady_state": r.no_steady_state,
        "histogram_underflow": float(r.histogram[0]),
        "histogram_overflow": float(r.histogram[-2]),
        "histogram_no_steady_state": float(r.histogram[-1]),
        "inputs": ", ".join(f"{k} ~ {v.describe()}" for k, v in spec.distributions.items()),
        "tetherjax_version": __version__, "risk_file": spec.text,
    }
    if r.method == "importance":
        attrs["beta"] = r.beta
    if design is not None:
        attrs.update(design_name=design.name, design_value=design.value,
                     design_target=design.target, design_probability=design.probability,
                     design_interval_high=design.interval[1])
    return xr.Dataset(data, coords=coords, attrs=attrs)


def write_netcdf(ds, path: Path) -> Path:
    from .._sweep.file import write_netcdf as write

    return write(ds, path)


def summary(run: RiskRun) -> str:
    """The answer in a few lines."""
    from .._output.units import unit_of, with_unit

    r = run.risk
    lo, hi = r.interval
    what = {"wilson": "Wilson", "clopper-pearson": "Clopper–Pearson"}.get(
        r.interval_method, "normal-approximation")
    lines = [
        f"{run.spec.name}: {r.samples:,} samples ({'Monte Carlo' if r.method == 'mc' else 'importance sampling'}), "
        f"inputs {', '.join(r.names)}",
        f"  P(unstable) = {r.probability:.4g}   {r.confidence:.0%} {what} interval "
        f"[{lo:.4g}, {hi:.4g}]",
    ]
    if r.no_steady_state > 0:
        lines.append(f"  of which no steady state: {r.no_steady_state:.3g}")
    m = r.margin[np.isfinite(r.margin)]
    if m.size:
        q = np.quantile(m, [0.05, 0.5, 0.95])
        lines.append(f"  margin λ*/λ: median {q[1]:.4g}, 5-95 % [{q[0]:.4g}, {q[2]:.4g}] "
                     f"(first {r.margin.size:,} samples)")
    if r.method == "importance":
        point = ", ".join(with_unit(f"{k} = {v:.6g}", unit_of(k)) for k, v in r.design_point.items())
        lines.append(f"  design point: {point} (β = {r.beta:.3f})")
    d = run.design
    if d is not None:
        lines.append(
            f"  design: smallest {d.name} with the {d.confidence:.0%} upper bound of "
            f"P(unstable) <= {d.target:g}: {with_unit(f'{d.name} = {d.value:.6g}', unit_of(d.name))}  "
            f"(P = {d.probability:.3g}, upper {d.interval[1]:.3g}; {d.iterations} steps after "
            f"the bracket)")
    lines.append("  wrote " + ", ".join(str(p) for p in run.paths))
    return "\n".join(lines)
