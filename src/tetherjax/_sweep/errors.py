"""The one error of sweep files (both the Note's groups and physical inputs)."""


class SweepFileError(ValueError):
    """A sweep file that cannot be run; the message names the file and the key.

    Examples:
        >>> import pathlib, tempfile
        >>> import tetherjax as tj
        >>> path = pathlib.Path(tempfile.mkdtemp()) / "s.toml"
        >>> _ = path.write_text('name = "s"\\n[axes.lamda]\\nstart = 1e-6\\nstop = 1e-3\\nnum = 4\\n')
        >>> try:
        ...     tj.load_sweep_file(path)
        ... except tj.SweepFileError as exc:
        ...     print(str(exc).split(": ", 1)[1])
        ...
        axes.lamda: 'lamda' is not a parameter (did you mean 'lam'?); parameters are lam, ea_m, rho_cds_m, radius, omega, omega_earth, l0
    """
