"""The sweep-file schema, as ``tetherjax sweep --schema`` prints it and the docs show it."""

SCHEMA = r"""
# Sweep files

A sweep file describes a grid of parameter values and the map to draw from it.

    tetherjax sweep sweeps/paper-lambda-ea.toml             # -> results/paper-lambda-ea.nc, .png
    tetherjax sweep FILE.toml -o DIR --chunk-size 100000    # another folder, smaller chunks
    tetherjax sweep FILE.toml --quiet                       # no progress bar, no summary

The command writes `DIR/NAME.nc` (NetCDF-4; `xarray.open_dataset` reads it back
unchanged) and `DIR/NAME.png`, and prints the number of points, the share with a
steady state and the share stable, and the time taken.  The default `DIR` is
`results/`.  Like every `tetherjax` command it keeps compiled kernels between runs
in `~/.cache/tetherjax/jax` (`TETHERJAX_CACHE_DIR` chooses another folder,
`TETHERJAX_CACHE_DIR=off` turns the cache off), so a second run of a file, or of
another file with the same grid shape, skips the seconds of compilation.

From Python, the same thing is `tetherjax.run_sweep_file(path, out_dir)`, and the
engine itself is `tetherjax.sweep(axes, fixed, quantities)`.  Grids too big for memory,
several devices and several hosts: see [Scale-out](#scale-out-many-devices-many-hosts-results-on-disk).

## The format (TOML)

```toml
name = "paper-lambda-ea"          # required: the output files are NAME.nc and NAME.png
description = "..."               # optional, copied into the NetCDF attributes
quantities = ["stable", "lambda_crit"]   # optional: a subset to compute (default: all)

[fixed]                           # fields held constant; the rest take the Note's values
rho_cds_m = 2e-9

[axes.lam]                        # one table per swept field, in dimension order
start = 1e-7
stop = 1e-3
num = 160
spacing = "log"                   # or "linear" (the default)

[axes.ea_m]
values = [5.0, 10.0, 20.0, 50.0]  # explicit values instead of start/stop/num
# spacing = "log"                 # optional with values: how the axis is drawn

[plot]                            # optional
x = "ea_m"                        # horizontal axis (default: the first axis other than lam)
y = "lam"                         # vertical axis (default: lam if swept)
quantity = "growth_rate"          # default: growth_rate (stable if it is not computed)
slice = { rho_cds_m = 4e-9 }      # other swept axes at their nearest value
panels = 6                        # otherwise: one panel per value of the third axis, at most 6
```

Fields (SI units; the Note's values are the defaults of `[fixed]`):

| field | meaning | unit | the Note |
|---|---|---|---|
| `lam` | density gradient λ = −d ln ρ / dh | 1/m | 1.5e-4 |
| `ea_m` | tether stiffness per subsatellite mass EA/m | N/kg | 20 |
| `rho_cds_m` | drag parameter ρ_s C_D S/m | 1/m | 2e-9 |
| `radius` | orbit radius R | m | 6.6e6 |
| `omega` | orbital rate ω | 1/s | 1.18e-3 |
| `omega_earth` | rotation rate Ω of the Earth and its atmosphere | 1/s | 7e-5 |
| `l0` | unstretched tether length | m | 1e5 |

Quantities (data variables of `NAME.nc`):

| name | meaning | unit | dimensions |
|---|---|---|---|
| `growth_rate` | max Re s of the least stable mode (> 0: unstable) | 1/s | all |
| `frequency` | \|Im s\| of that mode | rad/s | all |
| `stable` | exact stability (Routh–Hurwitz), bool | | all |
| `valid` | a steady state exists and the inputs are physical, bool (always written) | | all |
| `lambda_crit` | exact critical density gradient λ* | 1/m | all but `lam` |
| `lambda_crit_approx` | the Note's Eq. (21) | 1/m | all but `lam` |
| `X`, `Z`, `l` | steady state X_s, Z_s, l_s | m | all but `lam` |
| `tension_m` | steady tension T_s/m | N/kg | all but `lam` |
| `strain` | tether strain ε | 1 | all but `lam` |

The λ-free quantities do not depend on λ and are stored once per point of the other
axes (xarray broadcasts them: `ds.lam < ds.lambda_crit` works).  Where no steady state
exists the floats are NaN and `valid` is False; the map shows those points in grey.
The file's attributes record the fixed parameters (`fixed_<field>`), the tetherjax
version, the sweep's name and the whole text of the sweep file.

Mistakes are reported as one line naming the file, the key and what is allowed, and
the command exits with status 2: unknown keys, unknown field names, a field both fixed
and swept, empty or non-monotonic axes, `num` < 1, `start` = `stop` with `num` > 1,
log spacing with non-positive bounds, wrong types, non-finite numbers, a plot naming
an axis that is not swept or a quantity that is not computed, more than one
unsliced axis besides the plot's two.

## The map

A 2-D map of the quantity over the plot's plane: growth rate on a symmetric-log
diverging scale (red grows, blue decays, white at the boundary), `stable` in two
colours, other quantities on a sequential scale; grey where no steady state exists;
log axes where the axis is log-spaced.  The exact boundary (black, solid) and the
Note's Eq. (21) (green, dashed) are drawn over it: as curves λ*(other axis) when λ is
one of the plot's axes, otherwise as the contours λ* = λ and λ*_(21) = λ at the
plane's λ.  With a third swept axis the map has one panel per value (at most 6,
evenly chosen, first and last included) unless `slice` picks one.

## Files here

| file | grid | points | what it shows |
|---|---|---|---|
| `paper-lambda-ea.toml` | λ × EA/m at ρ_s C_D S/m = 2e-9 1/m | 19,200 | the Note's plane (Quick start) |
| `paper-lambda-ea-rho4e-9.toml` | λ × EA/m at ρ_s C_D S/m = 4e-9 1/m | 19,200 | the Note's second drag value |
| `paper-lambda-rho.toml` | λ × ρ_s C_D S/m at EA/m = 20 N/kg | 18,000 | the effect of drag |
| `paper-3d.toml` | λ × EA/m × ρ_s C_D S/m | 64,800 | six panels, one per drag value |
| `paper-3d-stable-256.toml` | λ × EA/m × ρ_s C_D S/m, stability only | 16,777,216 | the 256³ grid of the benchmark |

Files with a top-level `[system]` or `[atmosphere]` table (the `altitude-*` files)
describe a physical system (altitude, atmosphere model, tether diameter) instead of the
Note's groups; `tetherjax sweep` hands them to the physical front end
(`tetherjax._physics.system_sweep`) and writes the NetCDF file and the summary in the same way.

### Physical sweeps (`altitude-*.toml`)

Schema:
- `name`, `description`.
- `[system]`: any `tetherjax.System` input (SI). Inputs not given take the Note's hardware.
- `[atmosphere]`: `model = "msis" | "exponential"`, then `preset`, `f107`, `f107a`, `ap`,
  `lat`, `lon`, `date`, `orbit_average`, `version`; or `rho0`, `scale_height`, `h0`, or
  `preset = "note"`.
- `[axes.NAME]`: `start`/`stop`/`num`/`spacing`, or `values`. NAME is any System input,
  or `preset`/`f107`/`f107a`/`ap`/`lat`/`lon` (msis), or `rho0`/`scale_height`/`h0`
  (exponential).
- `[stabilise] input, min, max`: the exact-boundary value of one input, with the
  operating point re-solved at every trial.
- `[plot]`: `kind = "lines"` with `panels` from stable, lam, growth_rate, critical,
  sub_altitude, rho_cds_m; or `kind = "map"` with `x`, `y`, `variable`.

Dataset contents: the Note's groups (lam, ea_m, rho_cds_m, radius, omega, omega_earth,
l0); the operating point (sub_altitude, density, residual, status, valid); stability
(growth_rate, frequency, stable, lambda_crit, lambda_crit_approx, margin); the steady
state (x_s, z_s, l_s, strain); the inputs (mass, cd, area, ea, and f107/f107a/ap for
NRLMSIS); with `[stabilise]`, NAME_crit and ea_m_crit.

| file | question | time (2 cores, compile included) |
|---|---|---|
| `altitude-solar-cycle.toml` | stability strip, λ vs λ*, growth rate and critical EA against main-satellite altitude, 150–650 km, for the 3 solar-activity presets | 4–11 s |
| `altitude-diameter-solar-min.toml` / `-max` | growth-rate map over altitude × tether diameter 0.5–6 mm (stiffer *and* draggier), with the boundary and the bisected critical diameter | 3–15 s |
| `altitude-exponential-note.toml` | the same questions in the Note's constant-λ atmosphere, 150–400 km | 7–10 s |

## Scale-out: many devices, many hosts, results on disk

    tetherjax sweep FILE.toml --dry-run --store FILE.zarr   # size it first: nothing is computed
    tetherjax sweep FILE.toml --store FILE.zarr             # results block by block to a Zarr store
    tetherjax sweep FILE.toml --store FILE.zarr             # again after a crash: resumes
    tetherjax sweep FILE.toml --devices 2                   # only the first 2 local devices

**Devices.** A sweep spreads its chunks over all of `jax.local_devices()`: every GPU of
the machine, or the CPU devices you ask XLA for.  Each device runs the single-device
program on its own chunk (`jax.shard_map` over a 1-D mesh), so the results are those
of a one-device run, bit for bit, whatever the number of devices (tested with 1, 3
and 4 forced CPU devices).  On a multi-GPU machine nothing needs to be set (with a CUDA
build of JAX, `pip install -U "jax[cuda12]"`); on a CPU, forced devices
(`XLA_FLAGS=--xla_force_host_platform_device_count=4`) share the same cores and give
no speed-up, since XLA already uses every core for one device (see the benchmark below).

**Results on disk.** With `--store PATH.zarr` (Python: `tetherjax.sweep(..., store="PATH.zarr")`)
the grid is cut into blocks of about `--chunk-size` points; each finished block is
written to the Zarr store (one Zarr chunk per variable) and the results are never held
in memory together.  `xarray.open_zarr("PATH.zarr")` opens the store as one Dataset,
lazily, with the same variables, coordinates and attributes as the in-memory result
(and the same values, bit for bit, in the tests).  The map `DIR/NAME.png` is drawn from
the store once it is complete; no NetCDF file is written.  The summary's shares of
steady states and stable points come from per-block counts, without reading the store.

**Crash safety.** A block counts as done only when its completion marker
`PATH/.tetherjax/done/<block>` exists; the marker is written after the block's data,
to a temporary file renamed into place (`os.replace`, atomic).  A run killed at any
moment (SIGKILL, a scheduler's time limit) and started again with the same command
computes only the blocks without a marker, overwriting whatever was half written, and
ends with the store an uninterrupted run writes (tested by killing a real run part-way).
The store also survives a change of `--chunk-size` or of the device count between runs
(the store's blocks are kept).  It does not fsync: a power cut can lose what the
operating system had not yet written to disk.  The store's attributes hold a
fingerprint (SHA-256) of the sweep: its dimensions, every axis value, the fixed
parameters, the quantities and the tetherjax version.  Starting into a store made by
another sweep stops with a message naming the difference, e.g.

    tetherjax sweep: error: big.zarr holds another sweep (axis lam: store has 1000 values 1e-07 .. 0.001,
    this sweep 500 values 1e-07 .. 0.001); refusing to mix results: remove it or choose another store

**Several hosts.** Start the same command on every host with `--distributed` and a
store on a file system all of them share.  `--distributed` calls
`jax.distributed.initialize()`, which finds its coordinator by itself under SLURM (and
other schedulers JAX knows); elsewhere give it `JAX_COORDINATOR_ADDRESS=host:port`,
`JAX_NUM_PROCESSES` and `JAX_PROCESS_ID`.  Process p computes the blocks whose index
modulo the number of processes is p, on its own local devices; process 0 creates the
store and the others wait for it.  No data pass between hosts, so a host that dies
loses only its own blocks: run the job again and only the missing blocks are computed.
On SLURM, one process per node:

    srun --nodes=4 --ntasks-per-node=1 tetherjax sweep big.toml --distributed --store /shared/big.zarr

Without a scheduler (two processes on two hosts, or on one machine as here):

    JAX_COORDINATOR_ADDRESS=node0:12366 JAX_NUM_PROCESSES=2 JAX_PROCESS_ID=0 \
        tetherjax sweep big.toml --distributed --store /shared/big.zarr &     # on node0
    JAX_COORDINATOR_ADDRESS=node0:12366 JAX_NUM_PROCESSES=2 JAX_PROCESS_ID=1 \
        tetherjax sweep big.toml --distributed --store /shared/big.zarr       # on node1

Each process prints its own summary; the one that finds the store complete at its end
says so and draws the map.  This was tested with two processes on one machine
(coordinator on localhost); runs on several real hosts have not been tried.

**Dry run.** `--dry-run` prints the grid size, the chunking, the devices, the estimated
memory per process and the time, from a probe: one compiled step of the kernel (and,
with a store, writing one block to a throwaway store), without running the sweep.

**Example: 10⁹ points.** `big.toml`, exact stability over 1000³ λ × EA/m × ρ_s C_D S/m:

```toml
name = "big"
quantities = ["stable"]
[axes.lam]
start = 1e-7
stop = 1e-3
num = 1000
spacing = "log"
[axes.ea_m]
start = 0.3
stop = 200.0
num = 1000
spacing = "log"
[axes.rho_cds_m]
start = 1e-10
stop = 2e-8
num = 1000
spacing = "log"
[plot]
x = "ea_m"
y = "lam"
quantity = "stable"
slice = { rho_cds_m = 2e-9 }
```

On a shared 2-core machine (CPU, one device):

    $ tetherjax sweep big.toml --dry-run --store big.zarr
    big (dry run, nothing computed beyond the probe)
    grid: 1,000,000,000 points (lam 1,000 × ea_m 1,000 × rho_cds_m 1,000)
    quantities: stable, valid
    chunking: 256 blocks of at most 3,906,250 points
    devices: 1 per process × 1 process(es)
    results: 1,907.3 MiB uncompressed, written to big.zarr block by block
    memory: about 462 MiB per process (350 MiB runtime + working set)
    time: about 5.79 s (probe: 1.73e+08 points/s on 1 device(s), writing one block included, compilation not included)

    $ tetherjax sweep big.toml --store big.zarr -o results
    big: 1,000,000,000 points (lam 1000 × ea_m 1000 × rho_cds_m 1000)
      steady state at 91.9%, stable at 43.6% of the 1,000,000,000 points done
      store: 256 of 256 blocks done, complete
      swept in 4.31 s (2.32e+08 points/s, including JIT compilation or its cache); 1,000,000,000 points computed by this run
      wrote big.zarr, results/big.png

The whole command (map included) peaked at 550 MiB of resident memory
(`/usr/bin/time -v`); the store takes 10 MiB on disk (the booleans compress well).
Killed with `kill -9` after 3 s and started again, it resumed at 64% (86 of 256 blocks
done) and ended with a store identical to the uninterrupted one:

    >>> import xarray as xr
    >>> ds = xr.open_zarr("big.zarr")          # 2 GB of booleans, read lazily
    >>> float(ds.stable.sel(rho_cds_m=2e-9, method="nearest").mean())
    0.456263

`python benchmarks/scaleout.py` (35 s) measures throughput against 1, 2 and 4 forced
CPU devices, each in a fresh process, and the peak memory of the 10⁹-point sweep in a
child process (results in `benchmarks/results/scaleout.csv`).  On the shared 2-core
machine (load about 1.4):

| sweep | points | 1 device | 2 devices | 4 devices |
|---|---|---|---|---|
| every quantity, 96³ | 884,736 | 3.95e6 pts/s | 3.97e6 pts/s | 2.75e6 pts/s |
| exact stability, 256³ | 16,777,216 | 1.06e9 pts/s | 0.88e9 pts/s | 0.85e9 pts/s |
| exact stability to a store, 1000³ | 10⁹ | 4.8 s, peak RSS 351 MiB | | |

Every multi-device result was identical to the 1-device one, bit for bit.  What this
shows: the sharded path works, costs little and changes no bit.  What it cannot show:
a speed-up.  Forced CPU devices are logical devices on the same 2 cores, and XLA
already spreads one device's work over both, so extra devices only add dispatches;
speed-up needs devices with their own compute (GPUs, hosts), which were not available.
"""
