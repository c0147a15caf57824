"""The ``tetherjax`` command line's arguments: every command's parser, built without
importing the ``tetherjax`` package (whose ``__init__`` loads JAX, seconds on a small
machine), so that ``tetherjax --help`` and an argument error answer at once.

The launcher (:func:`tetherjax_cli.main`) parses the command line with
:func:`build_parser` first; only a valid command line goes on to import tetherjax and
run the command, whose function each sub-parser names as ``"module:function"``
(``args.func``).  What the parsers need from the package — the Note's parameter table
(``tetherjax/_model/fields.py``) and the nearest-name suggestion
(``tetherjax/_files/reader.py``) — lives in modules that import only the standard
library; they are loaded from their files when the package is not imported yet."""

from __future__ import annotations

import argparse
import importlib
import importlib.util
import math
import re
import sys
from pathlib import Path
from types import ModuleType

DEFAULT_SAMPLES = 33
"""Default grid points of ``boundary --samples`` (that of ``tetherjax.find_boundary``;
a test keeps the two equal)."""


def _stdlib_module(dotted: str) -> ModuleType:
    """``tetherjax.<dotted>``, a module that imports only the standard library: the
    package's own once it is imported, else loaded from its file without running
    ``tetherjax/__init__.py``."""
    full = f"tetherjax.{dotted}"
    if "tetherjax" in sys.modules:
        return importlib.import_module(full)
    alias = f"tetherjax_cli._loaded.{dotted}"
    if alias in sys.modules:
        return sys.modules[alias]
    package = importlib.util.find_spec("tetherjax")  # finds it; does not import it
    if package is None or not package.submodule_search_locations:
        return importlib.import_module(full)
    path = Path(list(package.submodule_search_locations)[0], *dotted.split(".")).with_suffix(".py")
    spec = importlib.util.spec_from_file_location(alias, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[alias] = module  # dataclasses and typing look modules up by name
    spec.loader.exec_module(module)
    return module


def _fields() -> ModuleType:
    return _stdlib_module("_model.fields")


def _suggestion(word: str, choices) -> str:
    return _stdlib_module("_files.reader").suggestion(word, choices)


class _Version(argparse.Action):
    """``--version``: the installed version, looked up only when asked for
    (``importlib.metadata`` takes a noticeable part of a second to import)."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, default=argparse.SUPPRESS,
                 help="show the version and exit"):
        super().__init__(option_strings, dest=dest, default=default, nargs=0, help=help)

    def __call__(self, parser, namespace, values, option_string=None):
        from importlib import metadata

        try:
            version = metadata.version("tetherjax")
        except metadata.PackageNotFoundError:  # a source tree without install
            version = "0+unknown"
        parser.exit(message=f"tetherjax {version}\n")


class Parser(argparse.ArgumentParser):
    """argparse that also reads "-2e-9" as a negative number, not as an option, so
    that a negative value reaches the physical checks and their message; reports a
    usage error as one line, and an unknown option with the nearest known one
    ("did you mean --lam?"; Python 3.11's argparse suggests nothing)."""

    def __init__(self, *args, **kwargs):
        super().__init__(*args, **kwargs)
        self._negative_number_matcher = re.compile(r"^-(\d+\.?\d*|\.\d+)([eE][-+]?\d+)?$|^-(inf|nan)$")

    def parse_args(self, args=None, namespace=None):
        namespace, extras = self.parse_known_args(args, namespace)
        if extras:
            # Name the command's own options: the unknown flag was given to it.
            parser = self._command_parser(namespace) or self
            parser.error(f"unrecognized arguments: {' '.join(extras)}"
                         + parser._suggestions(extras))
        return namespace

    def _command_parser(self, namespace) -> "argparse.ArgumentParser | None":
        for action in self._actions:
            if isinstance(action, argparse._SubParsersAction):
                return action.choices.get(getattr(namespace, action.dest, None))
        return None

    def _suggestions(self, extras: list[str]) -> str:
        known = [s for a in self._actions for s in a.option_strings if s.startswith("--")]
        hints = []
        for word in extras:
            flag = word.split("=", 1)[0]
            if flag.startswith("--"):
                hint = _suggestion(flag, known)
                if hint:
                    hints.append(f"{flag}: {hint.strip(' ()')}")
        return f" ({'; '.join(hints)})" if hints else ""

    def error(self, message: str):
        """One line, exit status 2 (argparse's own adds the usage); a misspelled
        command or choice gets the nearest valid one."""
        wrong = re.search(r"invalid choice: '([^']*)' \(choose from (.*)\)$", message)
        if wrong:
            message += _suggestion(wrong.group(1), re.findall(r"'([^']*)'", wrong.group(2)))
        self.exit(2, f"{self.prog}: error: {message} (see {self.prog} --help)\n")


def add_param_args(parser: argparse.ArgumentParser, skip: tuple[str, ...] = ()) -> None:
    """Add ``--lam --ea-m --rho-cds-m --radius --omega --omega-earth --l0`` (defaults:
    the Note's numeric example) to a command, except the fields in ``skip``."""
    table = _fields()
    group = parser.add_argument_group("system parameters (default: the Note's example)")
    for name in table.FIELDS:
        if name in skip:
            continue
        group.add_argument(
            "--" + name.replace("_", "-"),
            dest=name,
            type=float,
            default=table.PAPER[name],
            metavar="VALUE",
            help=f"{table.LONG_NAMES[name]} ({table.UNITS[name]}; default {table.PAPER[name]:g})",
        )


def build_parser() -> argparse.ArgumentParser:
    """The parser of the whole command line; ``parse_args`` gives the command's
    arguments with ``func``, the ``"module:function"`` that runs it."""
    parser = Parser(
        prog="tetherjax",
        description="In-plane stability of a tethered subsatellite (Onoda & Watanabe).",
    )
    parser.add_argument("--version", action=_Version)
    parser.add_argument("--verbose", action="store_true",
                        help="show XLA's own log lines (compiler warnings; hidden by default), "
                             "anywhere on the command line")
    sub = parser.add_subparsers(
        dest="command", required=True, metavar="COMMAND", parser_class=Parser
    )
    for command in COMMANDS:
        command(sub)
    return parser


def resolve(func: str):
    """The function a ``"module:function"`` string names (imports its module)."""
    module, _, name = func.partition(":")
    return getattr(importlib.import_module(module), name)


# --------------------------------------------------------------------- the commands


def _paper(sub) -> None:
    paper = sub.add_parser(
        "paper",
        help="reproduce the Note's numeric example, Table 1 and Fig. 2",
        description="Print the Note's steady state, Eq. (21), the exact λ* and Table 1 "
        "beside the printed values, and write Fig. 2 as a PNG.",
    )
    paper.add_argument("-o", "--output", dest="out", default="results", metavar="DIR",
                       help="folder for the PNG (default results/; an existing PNG is replaced)")
    paper.add_argument("--out", dest="out", help=argparse.SUPPRESS)  # old spelling
    paper.add_argument("--json", action="store_true", help="print the comparison as JSON")
    paper.set_defaults(func="tetherjax._cli.paper:run_paper")

    point = sub.add_parser(
        "point",
        help="steady state, eigenvalues, growth rate and stability at one point",
        description="Evaluate one parameter point: steady state, eigenvalues, growth "
        "rate, exact stability, exact λ* and the Note's Eq. (21).",
    )
    add_param_args(point)
    point.add_argument("--json", action="store_true", help="print JSON instead of text")
    point.set_defaults(func="tetherjax._cli.paper:run_point")


_BOUNDARY_DESCRIPTION = """\
Solve for the value of one parameter (--solve-for) at which the system crosses the
exact stability boundary inside [--lo, --hi], all other parameters from their flags
(default: the Note's example), and print it with its derivative with respect to each
other parameter.  The flag of the parameter solved for is ignored.  Exit status 2, with
a one-line message, where the bracket holds no crossing, several, or leaves the domain
where a steady state exists.
"""


_BOUNDARY_EXAMPLE = """\
example: the smallest EA/m that keeps the Note's 115 km case stable
  tetherjax boundary --solve-for ea_m --lo 1 --hi 1e4
"""


def _boundary(subparsers: argparse._SubParsersAction) -> None:
    FIELDS = _fields().FIELDS
    parser = subparsers.add_parser(
        "boundary",
        help="exact stability boundary in one parameter, with its gradient",
        description=_BOUNDARY_DESCRIPTION,
        epilog=_BOUNDARY_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--solve-for", required=True, choices=FIELDS, metavar="NAME",
        help=f"the parameter to solve for, one of: {', '.join(FIELDS)}",
    )  # fmt: skip
    parser.add_argument("--lo", type=float, required=True, metavar="A",
                        help="lower end of the bracket (unit of NAME)")  # fmt: skip
    parser.add_argument("--hi", type=float, required=True, metavar="B",
                        help="upper end of the bracket (unit of NAME)")  # fmt: skip
    parser.add_argument(
        "--samples", type=int, default=DEFAULT_SAMPLES, metavar="N",
        help=f"grid points on which crossings are counted (default {DEFAULT_SAMPLES}, "
        "at most 1,000,000)",
    )  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    add_param_args(parser)
    parser.set_defaults(func="tetherjax._cli.boundary:run")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {value}")
    return value


def _sweep(subparsers) -> None:
    parser = subparsers.add_parser(
        "sweep",
        help="run a sweep file (TOML): NetCDF results and a stability map",
        description=(
            "Evaluate the stability of the Note's model over the parameter grid of a sweep "
            "file (its format: tetherjax sweep --schema) and write DIR/NAME.nc (NetCDF, readable with "
            "xarray.open_dataset) and DIR/NAME.png (the map)."
        ),
    )
    parser.add_argument(
        "file", metavar="FILE.toml", nargs="?", help="sweep file, e.g. sweeps/paper-lambda-ea.toml"
    )
    parser.add_argument("--schema", action="store_true",
                        help="print the sweep-file schema (Markdown) and exit")
    parser.add_argument(
        "-o", "--output", dest="out_dir", default="results", metavar="DIR",
        help="output folder for NAME.nc and NAME.png (default: results/); existing files "
        "of the same name are replaced (atomically, once the new ones are complete; a "
        "symbolic link there is replaced itself, its target untouched) and the summary says so",
    )
    parser.add_argument("--out-dir", dest="out_dir", help=argparse.SUPPRESS)  # old spelling
    parser.add_argument("--quiet", action="store_true", help="no progress bar and no summary")
    parser.add_argument(
        "--chunk-size",
        type=_positive_int,
        default=None,
        metavar="N",
        help="grid points per chunk (bounds memory; results do not depend on it)",
    )
    parser.add_argument(
        "--store",
        metavar="PATH.zarr",
        default=None,
        help=(
            "write the results block by block to this Zarr store (xarray.open_zarr reads "
            "it) instead of NAME.nc; run the same command again to resume a killed run"
        ),
    )
    parser.add_argument(
        "--devices",
        type=_positive_int,
        default=None,
        metavar="N",
        help="use the first N local JAX devices (default: all, e.g. every GPU)",
    )
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS|local:N",
        default=None,
        help=(
            "with --store: compute the store's blocks on a Dask cluster, one task per block "
            "(a scheduler's address tcp://HOST:PORT, or local:N for N worker processes "
            "on this machine); lost workers' blocks are redone; needs "
            "pip install 'tetherjax[cluster]'"
        ),
    )
    parser.add_argument(
        "--distributed",
        action="store_true",
        help=(
            "join a multi-host run: jax.distributed.initialize() (detects SLURM; else set "
            "JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, JAX_PROCESS_ID); needs --store "
            "on a shared file system"
        ),
    )
    parser.add_argument(
        "--distributed-timeout",
        type=float,
        default=None,
        metavar="S",
        help=(
            "with --distributed: seconds to wait for the other processes to join, and "
            "for a silent peer before it counts as lost (default 120, or "
            "$TETHERJAX_DISTRIBUTED_TIMEOUT); a missing or lost peer ends this process "
            "with one line, and the store resumes"
        ),
    )
    parser.add_argument(
        "--dry-run",
        action="store_true",
        help=(
            "print the grid size, chunking, devices and estimated memory and time "
            "(from a short timed probe) without computing the sweep"
        ),
    )
    parser.add_argument(
        "--allow-import",
        action="store_true",
        help=(
            "let the file's model = \"package.module:attribute\" import that module (runs "
            "its code); without it a file may name only registered models (tetherjax.models "
            "entry points, e.g. reel)"
        ),
    )
    parser.set_defaults(func="tetherjax._cli.sweep:run")


SIMULATE_MODES = ("least_stable", "fast", "slow", "0", "1", "2", "3")


def _simulate(subparsers) -> None:
    parser = subparsers.add_parser(
        "simulate",
        help="nonlinear time-domain run: growth of the swinging vs the linear theory",
        description=(
            "Integrate the nonlinear equations (1)-(8) from a small swing on a linear "
            "eigenmode (or an offset), measure the growth rate and compare it with the "
            "linear one, find where the growth leaves the linear theory (10 %) and stop "
            "where the tether goes slack (l <= l0, where the model leaves its "
            "assumptions).  Writes trajectory.nc (xarray/netCDF), locus.png and "
            "amplitude.png to the output folder."
        ),
    )
    add_param_args(parser)
    run_group = parser.add_argument_group("the run")
    run_group.add_argument("--orbits", type=float, default=10.0,
                           help="duration in orbits 2π/ω (default 10)")
    run_group.add_argument("-o", "--output", default="results", metavar="DIR",
                           help="folder for trajectory.nc, locus.png, amplitude.png "
                           "(default results/; existing files are replaced)")
    run_group.add_argument("--mode", default="least_stable", choices=SIMULATE_MODES,
                           help="eigenmode to start on (default: the least stable); "
                           "0, 1: fast pair, 2, 3: slow pair")
    run_group.add_argument("--amplitude", type=float, default=1.0, metavar="M",
                           help="initial semi-major axis of the mode's ellipse (m, default 1)")
    run_group.add_argument("--offset", type=float, nargs=4, default=None,
                           metavar=("X", "Z", "XDOT", "ZDOT"),
                           help="start from the steady state plus this offset (m, m/s) "
                           "instead of on a mode")
    run_group.add_argument("--points", type=int, default=None,
                           help="output samples (default 100 per orbit + 1)")
    run_group.add_argument("--rtol", type=float, default=1e-9, help="relative tolerance (1e-9)")
    run_group.add_argument("--atol", type=float, default=None, metavar="M",
                           help="absolute tolerance on the position deviation (m; "
                           "default rtol times the initial deviation)")
    run_group.add_argument("--solver", default="tsit5", choices=("tsit5", "dopri5", "dopri8"),
                           help="explicit Runge-Kutta method of diffrax: tsit5 (default), "
                           "dopri5 or dopri8 (8th order, for tight tolerances)")
    run_group.add_argument("--fit-max-amplitude", type=float, default=None, metavar="M",
                           help="fit the growth rate on amplitudes up to this (m; default "
                           "max(100 m, 3 x the initial amplitude))")
    run_group.add_argument("--no-check", action="store_true",
                           help="skip the rerun at 100x tighter tolerances")
    run_group.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.set_defaults(func="tetherjax._cli.simulate:run")


_CRITICALITY_DESCRIPTION = """\
Map the first Lyapunov coefficient l1 of the Hopf bifurcation on the exact stability
boundary λ* over a grid of ρ_s C_D S/m (x) and EA/m (y), other parameters from their
flags; l1 < 0 (supercritical): just past λ* the swing saturates on a small stable cycle;
l1 > 0 (subcritical): it runs away.  Bautin points (l1 = 0) are solved between grid
rows.  Writes DIR/criticality.nc and DIR/criticality.png.  With --point, print the
criticality at the parameters given instead (no files).
"""


def _range(text: str) -> tuple[float, float, int]:
    try:
        lo, hi, n = text.split(":")
        out = float(lo), float(hi), int(n)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected LO:HI:N, got {text!r}") from None
    if not (0 < out[0] < out[1] and math.isfinite(out[1]) and out[2] >= 2):
        raise argparse.ArgumentTypeError(f"need LO:HI:N with 0 < LO < HI finite and N >= 2, got {text!r}")
    return out


def _criticality(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "criticality", help="sub- or supercritical onset past λ*: l1 map and Bautin points",
        description=_CRITICALITY_DESCRIPTION, formatter_class=argparse.RawDescriptionHelpFormatter,
    )  # fmt: skip
    parser.add_argument("--rho-range", type=_range, default=(1e-10, 1.5e-8, 48), metavar="LO:HI:N",
                        help="ρ_s C_D S/m axis, geometric (1/m; default 1e-10:1.5e-8:48)")
    parser.add_argument("--ea-range", type=_range, default=(0.5, 200.0, 48), metavar="LO:HI:N",
                        help="EA/m axis, geometric (N/kg; default 0.5:200:48)")
    parser.add_argument("-o", "--output", default="results", metavar="DIR", help="output folder")
    parser.add_argument("--point", action="store_true", help="one point, the parameters of the flags")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quiet", action="store_true", help="no progress on the terminal")
    add_param_args(parser, skip=("lam",))
    parser.add_argument("--scheduler", metavar="ADDRESS|local:N", default=None,
                        help="compute the map on a Dask cluster, one task per block of rows "
                        "(a scheduler's address tcp://HOST:PORT, or local:N worker processes "
                        "on this machine); the same values, bit for bit; needs "
                        "pip install 'tetherjax[cluster]'")
    parser.set_defaults(func="tetherjax._cli.criticality:run")


# flag: (System input, help); units are SI, the defaults the Note's hardware.
SYSTEM_HARDWARE = (
    ("altitude", "main-satellite altitude above the equatorial radius (m; default: the "
     "Note's R = 6.6e6 m)"),
    ("radius", "main-satellite orbit radius R (m), instead of --altitude"),
    ("mass", "subsatellite mass m (kg; default 500)"),
    ("cd", "drag coefficient C_D (default 2.2)"),
    ("area", "total drag area S (m²), instead of --body-area + tether diameter × drag length"),
    ("body_area", "subsatellite projected area (m²; default 2)"),
    ("tether_diameter", "tether diameter (m; default 1.2e-3)"),
    ("drag_length", "lumped tether drag length (m; default 6667)"),
    ("l0", "unstretched tether length l0 (m; default 1e5)"),
    ("ea", "tether axial stiffness EA (N), instead of --youngs-modulus"),
    ("youngs_modulus", "tether Young's modulus E (Pa; default 8.84e9, the Note's 1e4 N at 1.2 mm)"),
    ("min_altitude", "lowest accepted subsatellite altitude (m; default 80e3)"),
)


SYSTEM_ACTIVITY = ("f107", "f107a", "ap")


def _system(subparsers) -> None:
    parser = subparsers.add_parser(
        "system",
        help="a physical system in an atmosphere: operating point, stability, critical EA",
        description=(
            "Solve the operating point of a physical tethered system (the subsatellite's "
            "own altitude, ρ_s and λ = -d ln ρ/dh there, from NRLMSIS 2.1 or an exponential "
            "atmosphere), and report the Note's groups, stability, λ*, the margin λ*/λ and "
            "the critical EA and tether diameter (operating point re-solved). SI units; "
            "inputs not given are the Note's hardware."
        ),
    )
    hw = parser.add_argument_group("hardware (SI; default: the Note's)")
    for name, text in SYSTEM_HARDWARE:
        hw.add_argument("--" + name.replace("_", "-"), dest=name, type=float, default=None,
                        metavar="VALUE", help=text)
    atm = parser.add_argument_group("atmosphere")
    atm.add_argument("--atmosphere", choices=("msis", "exponential"), default="msis",
                     help="NRLMSIS 2.1 through pymsis (default) or the Note's exponential model")
    atm.add_argument("--preset", choices=("solar-min", "moderate", "solar-max"), default=None,
                     help="solar-activity level (default: moderate unless --f107 etc.)")
    for name, text in (("f107", "daily F10.7 (sfu)"), ("f107a", "81-day mean F10.7 (sfu)"),
                       ("ap", "daily Ap")):
        atm.add_argument("--" + name, dest=name, type=float, default=None, metavar="VALUE",
                         help=text)
    atm.add_argument("--orbit-average", action="store_true",
                     help="average NRLMSIS over local time (24 longitudes)")
    atm.add_argument("--date", default=None, help="UTC epoch, ISO 8601 (default 2000-03-20T12:00:00)")
    parser.add_argument("--json", action="store_true", help="machine-readable output")
    parser.set_defaults(func="tetherjax._cli.system:run")


def _verify(subparsers) -> None:
    parser = subparsers.add_parser(
        "verify",
        help="check a sweep store (--store) against the checksums of its blocks and its manifest",
        description=(
            "Check every marked block of a Zarr sweep store: its chunk files must be "
            "present with the CRC-32 its marker recorded, and its marker must parse and "
            "match its digest. Check the store against the manifest written when it was "
            "created: every metadata document (.zarray, .zattrs, .zgroup, the consolidated "
            ".zmetadata) property by property, every coordinate chunk by its SHA-256; each "
            "difference is named (document, array, property or chunk). Exit status 0 if no "
            "block is bad and nothing differs (the store may still be incomplete), 1 "
            "otherwise: run the same sweep again to compute bad blocks again; a store whose "
            "metadata or coordinates differ is refused by a resumed sweep: remove it."
        ),
    )
    parser.add_argument("store", metavar="STORE.zarr", help="the store, as given to --store")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")
    parser.set_defaults(func="tetherjax._cli.verify:run")


_MODEL_BOUNDARY_EXAMPLE = """\
example: the smallest reel damping gain that stabilises the Note's unstable case
  tetherjax model-boundary --model tetherjax.models:reel --solve-for k_v --lo 1 --hi 1000 --set lam=1.5e-4
"""


_MODEL_BOUNDARY_DESCRIPTION = 'tetherjax model-boundary: the stability boundary of any tetherjax.Model (named\npackage.module:attribute) in one of its parameters, its kind (hopf or fold) and\nits gradient with respect to every other parameter (implicit function theorem).'


def _model_arguments(parser: argparse.ArgumentParser, flag: str, flag_help: str, lo_help: str, hi_help: str) -> None:
    """--model, the parameter ``flag``, --lo, --hi and --set: the arguments of the
    commands that run one of a model's parameters over a range."""
    parser.add_argument("--model", required=True, metavar="MODULE:ATTR",
                        help="the model, e.g. tetherjax.models:reel or mypackage.models:lorenz")  # fmt: skip
    parser.add_argument(flag, required=True, metavar="NAME", help=flag_help)
    parser.add_argument("--lo", type=float, required=True, metavar="A", help=lo_help)
    parser.add_argument("--hi", type=float, required=True, metavar="B", help=hi_help)
    parser.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                        help="another parameter's value (repeatable; default: the model's)")  # fmt: skip


def _model_boundary(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "model-boundary",
        help="stability boundary of a user's tetherjax.Model in one parameter, with its gradient",
        description=_MODEL_BOUNDARY_DESCRIPTION,
        epilog=_MODEL_BOUNDARY_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _model_arguments(parser, "--solve-for", "the parameter to solve for", "lower end of the bracket",
                     "upper end of the bracket")  # fmt: skip
    parser.add_argument("--samples", type=int, default=33, metavar="N",
                        help="grid points on which crossings are counted (default 33)")  # fmt: skip
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quiet", action="store_true", help="no progress on the terminal")
    parser.set_defaults(func="tetherjax._cli.model_boundary:run")


_CONTINUE_EXAMPLE = """\
example: the Note's steady states in lambda, through its Hopf point lambda* = 2.2e-5 1/m
  tetherjax continue --model tetherjax.models:note --parameter lam --lo 1e-6 --hi 1e-4 -o results
"""


_CONTINUE_DESCRIPTION = 'tetherjax continue: the branch of steady states of any tetherjax.Model (named\npackage.module:attribute) in one parameter, through folds, with its folds and\nHopf points (pseudo-arclength continuation); writes the branch (NetCDF) and its\nfigure (PNG).'


def _continue(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "continue",
        help="follow a model's steady states in one parameter: folds, Hopf points, stability",
        description=_CONTINUE_DESCRIPTION,
        epilog=_CONTINUE_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _model_arguments(parser, "--parameter", "the parameter to continue in", "where the branch starts",
                     "the other end of the range")  # fmt: skip
    parser.add_argument("--state", default=None, metavar="NAME", help="the state drawn (default: the first)")
    parser.add_argument("--max-steps", type=int, default=2000, metavar="N", help="points at most (default 2000)")
    parser.add_argument("--max-step", type=float, default=0.05, metavar="H",
                        help="the largest step, in scaled arclength (a fraction of --hi − --lo; default 0.05)")  # fmt: skip
    parser.add_argument("-o", "--output", default="results", metavar="DIR", help="output folder (default: results)")
    parser.add_argument("--no-plots", action="store_true", help="write no PNG")
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--quiet", action="store_true", help="no progress on the terminal")
    parser.set_defaults(func="tetherjax._cli.continuation:run")


_RISK_DESCRIPTION = """\
Run a risk file (TOML; its format: tetherjax risk --schema): sample the uncertain inputs, classify
every sample by the exact Routh-Hurwitz test, and print P(unstable) with its interval
(Monte Carlo: Wilson, or Clopper-Pearson with interval = "clopper-pearson"), the
stability margin λ*/λ and, with a [design] table, the smallest design input whose
upper bound of P(unstable) meets the target.  Writes
OUT/NAME.nc and PNGs (margin histogram; P against the design input).  Exit status 2,
with a one-line message, on a bad file or non-physical input.
"""


_RISK_EXAMPLE = """\
example: the Note's tether with an uncertain density gradient
  tetherjax risk risks/paper-lambda-lognormal.toml
"""


def _risk(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "risk", help="probability of instability under uncertainty, and design",
        description=_RISK_DESCRIPTION, epilog=_RISK_EXAMPLE,
        formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", metavar="FILE.toml", nargs="?", help="risk file")
    parser.add_argument("--schema", action="store_true",
                        help="print the risk-file schema (Markdown) and exit")
    parser.add_argument("-o", "--output", default="results", metavar="DIR",
                        help="output folder (default: results)")
    parser.add_argument("--samples", type=int, default=None, metavar="N",
                        help="override the file's sample count")
    parser.add_argument("--no-plots", action="store_true", help="write no PNGs")
    parser.add_argument("--quiet", action="store_true",
                        help="no progress on the terminal (the summary is still printed)")
    parser.add_argument("--scheduler", metavar="ADDRESS|local:N", default=None,
                        help="classify the samples on a Dask cluster, one task per 2^20 "
                        "samples (a scheduler's address tcp://HOST:PORT, or local:N worker "
                        "processes on this machine); the same probability, bit for bit; needs "
                        "pip install 'tetherjax[cluster]'")
    parser.set_defaults(func="tetherjax._cli.risk:run")


COMMANDS = (_paper, _boundary, _sweep, _simulate, _criticality, _system, _verify,
            _model_boundary, _continue, _risk)
"""The commands in the order ``tetherjax --help`` lists them."""
