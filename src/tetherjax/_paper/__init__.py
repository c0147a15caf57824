"""The Note's printed numbers and Fig. 2, reproduced."""
