"""The build's f2py step (meson.build): numpy.f2py with the arguments given, then
the iso_fortran_env kinds made known to the Fortran wrappers it wrote.

f2py copies a dummy argument's kind as written, real(kind=real64), into the wrapper
of each routine with assumed-shape arguments (NAME-f2pywrappers2.f90) and into that
wrapper's interface block, but not the use statement that defines the kind (numpy
2.4): the file would not compile.  The C types of the kinds come from
fortran/.f2py_f2cmap (f2py's --f2cmap).

    python fortran/f2py_wrap.py SOURCES... -m NAME --build-dir DIR [f2py options]
"""
import subprocess
import sys
from pathlib import Path

#: every kind the kernels declare
USE = "      use, intrinsic :: iso_fortran_env, only: real64, int64, int32"


def with_kinds(text: str) -> str:
    """text with USE after each statement that opens a wrapper subroutine (continued
    over the lines that end in '&')."""
    out, opening = [], False
    for line in text.splitlines():
        out.append(line)
        if line.lstrip().startswith("subroutine f2pywrap_"):
            opening = True
        if opening and not line.rstrip().endswith("&"):
            out.append(USE)
            opening = False
    return "\n".join(out) + "\n"


def main(argv: list[str]) -> int:
    subprocess.run([sys.executable, "-m", "numpy.f2py", *argv], check=True)
    name = argv[argv.index("-m") + 1]
    path = Path(argv[argv.index("--build-dir") + 1]) / f"{name}-f2pywrappers2.f90"
    path.write_text(with_kinds(path.read_text()))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
