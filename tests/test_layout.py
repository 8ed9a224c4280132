"""pyflow/meson.build lists every Python source of the package (meson has no glob): a
module missing from the list would be absent from a non-editable install, and one
listed but gone would break the build.  Checked against the tree."""
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_meson_installs_every_python_module_and_nothing_else():
    text = (ROOT / "pyflow" / "meson.build").read_text()
    listed = set()
    for block in re.finditer(r"py\.install_sources\(\s*\[(.*?)\],\s*subdir:\s*'([^']+)'",
                             text, re.S):
        names, subdir = re.findall(r"'([^']+\.py)'", block.group(1)), block.group(2)
        for n in names:
            listed.add(n)
            # each file is listed under the subdir it installs into
            assert subdir == "/".join(["pyflow", *Path(n).parts[:-1]]), (n, subdir)
    tree = {str(p.relative_to(ROOT / "pyflow")) for p in (ROOT / "pyflow").rglob("*.py")}
    assert tree - listed == set(), f"not installed: {sorted(tree - listed)}"
    assert listed - tree == set(), f"listed but missing: {sorted(listed - tree)}"
