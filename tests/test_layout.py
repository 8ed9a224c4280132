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


def test_license_and_citation_are_there_and_agree_with_pyproject():
    import tomllib
    meta = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    lic = (ROOT / "LICENSE").read_text()
    assert meta["license"]["text"] == "MIT" and lic.startswith("MIT License")
    cff = (ROOT / "CITATION.cff").read_text()
    assert "cff-version: 1.2.0" in cff and f"version: {meta['version']}" in cff
    assert "license: MIT" in cff
    # the seed study it reproduces, with its four authors
    for name in ("Mazloum", "Stepanetz", "Dollet", "Ozawa"):
        assert f"family-names: {name}" in cff
