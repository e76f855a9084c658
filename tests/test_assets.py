"""The shipped three.js files: they match their manifest, and the checks find edits.

No npm is needed here: the refresh and the re-fetch comparison run against a stand-in
``npm`` (a small script) that lays out the package ``three`` from the committed files,
so the copying, the manifest and the comparisons are exercised; the real ``npm pack``
comparison is a step of ``.ci/run`` (when npm is present).
"""

from __future__ import annotations

import hashlib
import json
import stat
import sys
from pathlib import Path

import pytest

from dancegraph.web import assets


def test_committed_files_match_the_manifest():
    d = assets.vendor_dir()
    assert assets.check_assets() == []
    man = json.loads((d / assets.MANIFEST_FILE).read_text())
    lock = json.loads((Path(assets.__file__).parent / "package-lock.json").read_text())
    assert man["version"] == assets.three_version() == lock["packages"]["node_modules/three"][
        "version"]
    assert man["integrity"] == lock["packages"]["node_modules/three"]["integrity"]
    assert man["integrity"].startswith("sha512-")
    for name in (*assets.VENDOR_FILES, assets.LICENSE_FILE):
        data = (d / name).read_bytes()
        assert man["files"][name]["sha256"] == hashlib.sha256(data).hexdigest()
        assert man["files"][name]["bytes"] == len(data)
    assert "MIT" in (d / assets.LICENSE_FILE).read_text()
    # the page imports 'three' through an import map: the loader must be the release's
    assert "from 'three'" in (d / "BVHLoader.js").read_text()
    assert assets.missing_assets() == []


def _copy_vendor(dst: Path) -> Path:
    dst.mkdir()
    for f in assets.vendor_dir().iterdir():
        (dst / f.name).write_bytes(f.read_bytes())
    return dst


def test_check_finds_an_edited_a_missing_and_an_unlisted_file(tmp_path, capsys):
    d = _copy_vendor(tmp_path / "vendor")
    assert assets.check_assets(d) == []
    assert assets.main(["--check", "--dest", str(d)]) == 0
    with open(d / "BVHLoader.js", "a") as f:
        f.write("// edited by hand\n")
    (d / "OrbitControls.js").unlink()
    problems = assets.check_assets(d)
    assert len(problems) == 2
    assert any("BVHLoader.js: differs from the manifest" in p for p in problems)
    assert any("OrbitControls.js: missing" in p for p in problems)
    assert assets.main(["--check", "--dest", str(d)]) == 1
    assert "2 problem(s)" in capsys.readouterr().err
    man = json.loads((d / assets.MANIFEST_FILE).read_text())
    man["version"] = "0.0.1"
    (d / assets.MANIFEST_FILE).write_text(json.dumps(man))
    assert any("three 0.0.1, package.json pins" in p for p in assets.check_assets(d))
    (d / assets.MANIFEST_FILE).unlink()
    assert assets.check_assets(d)[0].endswith(f"{assets.MANIFEST_FILE}: missing")


def _package_tree() -> dict[str, bytes]:
    """The files of the npm package ``three`` that we vendor, from the committed copies."""
    d = assets.vendor_dir()
    tree = {rel: (d / name).read_bytes() for name, rel in assets.VENDOR_FILES.items()}
    tree["LICENSE"] = (d / assets.LICENSE_FILE).read_bytes()
    tree["package.json"] = json.dumps({"name": "three",
                                       "version": assets.three_version()}).encode()
    return tree


def _fake_npm(tmp_path: Path, tree: dict[str, bytes]) -> str:
    """A stand-in ``npm``: ``ci`` lays out node_modules/three, ``pack`` writes a tarball."""
    src = tmp_path / "three-src"
    for rel, data in tree.items():
        (src / rel).parent.mkdir(parents=True, exist_ok=True)
        (src / rel).write_bytes(data)
    script = tmp_path / "npm"
    script.write_text(f"""#!{sys.executable}
import os, shutil, sys, tarfile
src = {str(src)!r}
args = sys.argv[1:]
if args[0] == "ci":
    shutil.copytree(src, os.path.join(os.getcwd(), "node_modules", "three"))
elif args[0] == "pack":
    dest = args[args.index("--pack-destination") + 1]
    version = args[1].split("@")[1]
    with tarfile.open(os.path.join(dest, "three-" + version + ".tgz"), "w:gz") as tar:
        tar.add(src, arcname="package")
else:
    sys.exit("unexpected npm call: " + " ".join(args))
""")
    script.chmod(script.stat().st_mode | stat.S_IXUSR)
    return str(script)


def test_refresh_copies_the_files_and_writes_the_manifest(tmp_path):
    npm = _fake_npm(tmp_path, _package_tree())
    out = assets.install_assets(tmp_path / "fresh", npm=npm)
    assert assets.check_assets(out) == []
    for name in (*assets.VENDOR_FILES, assets.LICENSE_FILE, assets.MANIFEST_FILE):
        assert (out / name).read_bytes() == (assets.vendor_dir() / name).read_bytes()


def test_refresh_refuses_another_version(tmp_path):
    tree = _package_tree()
    tree["package.json"] = b'{"name": "three", "version": "0.1.0"}'
    with pytest.raises(RuntimeError, match="npm installed three 0.1.0, expected"):
        assets.install_assets(tmp_path / "fresh", npm=_fake_npm(tmp_path, tree))
    assert not (tmp_path / "fresh").exists()


def test_verify_with_npm_compares_every_file_and_the_tarball_hash(tmp_path):
    npm = _fake_npm(tmp_path, _package_tree())
    d = _copy_vendor(tmp_path / "vendor")
    # the stand-in's tarball is not the registry's: its sha512 differs from the lockfile
    problems = assets.verify_with_npm(d, npm=npm)
    assert len(problems) == 1 and "integrity" in problems[0]
    edited = (d / "three.core.js").read_bytes().replace(b"three", b"thrEE", 1)
    (d / "three.core.js").write_bytes(edited)
    problems = assets.verify_with_npm(d, npm=npm)
    assert any("three.core.js: differs from three/build/three.core.js" in p for p in problems)


def test_without_npm_the_refresh_says_so(tmp_path, monkeypatch):
    monkeypatch.setenv("PATH", str(tmp_path))
    with pytest.raises(RuntimeError, match="npm not found"):
        assets.install_assets(tmp_path / "x")
    assert assets.main(["--verify-npm"]) == 2



def test_the_package_data_ships_the_vendor_and_embedded_files():
    """pyproject's package-data globs cover every shipped file (wheel and sdist)."""
    import fnmatch
    import tomllib

    root = Path(__file__).resolve().parents[1]
    pkg = root / "src" / "dancegraph"
    globs = tomllib.loads((root / "pyproject.toml").read_text())["tool"]["setuptools"][
        "package-data"]["dancegraph"]
    shipped = [*(pkg / "web" / "static" / "vendor").iterdir(), *(pkg / "embedded").iterdir()]
    assert len(shipped) >= 8
    for f in shipped:
        rel = f.relative_to(pkg).as_posix()
        assert any(fnmatch.fnmatch(rel, g.replace("**/", "")) or fnmatch.fnmatch(rel, g)
                   for g in globs), rel
