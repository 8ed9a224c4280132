"""Studies built on the layers below: the comparison with the paper (results), the
accuracy study, the matrix of extremes (stability) and the benchmarks (bench).
Each is a command, ``python -m pyflow.<name>``."""
