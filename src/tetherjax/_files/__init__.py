"""Input files read by the shell (sweep files, risk files): one strict reader."""
