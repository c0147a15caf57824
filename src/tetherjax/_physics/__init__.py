"""Physical inputs: atmospheres and hardware -> the Note's parameter groups."""
