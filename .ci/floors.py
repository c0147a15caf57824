"""Write a pip constraints file pinning every dependency of pyproject.toml (the core
ones and the named extras) to its declared floor: `name>=X` becomes `name==X`.
CI installs with it to prove that the floors are true."""

import re
import sys
import tomllib
from pathlib import Path

project = tomllib.loads(Path(sys.argv[1] if len(sys.argv) > 1 else "pyproject.toml").read_text())["project"]
extras = sys.argv[2].split(",") if len(sys.argv) > 2 else []
specs = list(project["dependencies"])
for extra in extras:
    specs += project["optional-dependencies"][extra]
for spec in specs:
    m = re.fullmatch(r"\s*([A-Za-z0-9_.-]+)(\[[^\]]*\])?\s*>=\s*([^,;\s]+)\s*", spec)
    if m is None:
        sys.exit(f"floors.py: {spec!r} has no plain '>=' floor")
    print(f"{m.group(1)}=={m.group(3)}")
