"""The ``dancegraph convert`` and ``dancegraph info`` commands."""

from __future__ import annotations

import json

import numpy as np
import pytest
from conftest import CMU, MOCAP, require_path

from dancegraph.cli import main
from dancegraph.motion.io import load_motion
from dancegraph.motion.kinematics import forward_kinematics


@pytest.fixture(scope="module")
def amc_motion():
    return load_motion(require_path(CMU / "05_02.amc"), asf=CMU / "05.asf")


def test_convert_amc_to_bvh_keeps_the_kinematics(tmp_path, amc_motion, capsys):
    out = tmp_path / "05_02.bvh"
    status = main(["convert", str(CMU / "05_02.amc"), "--asf", str(CMU / "05.asf"), str(out),
                   "--fps", "120"])
    assert status == 0
    assert "1123 frames" in capsys.readouterr().out
    bvh = load_motion(out)
    assert bvh.fps == 120.0 and bvh.n_frames == 1123
    assert bvh.skeleton.names == amc_motion.skeleton.names
    assert bvh.skeleton.unit == pytest.approx(0.0254 / 0.45)
    err = np.abs(forward_kinematics(bvh) - forward_kinematics(amc_motion)).max()
    assert err < 1e-4


def test_convert_refuses_to_overwrite_without_force(tmp_path, capsys):
    out = tmp_path / "x.bvh"
    out.write_text("keep me")
    argv = ["convert", str(require_path(CMU / "05_03.amc")), str(out)]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "already exists" in err and err.count("\n") == 1
    assert out.read_text() == "keep me"
    assert main([*argv, "--force"]) == 0
    assert load_motion(out).n_frames == 434
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.bvh"]


def test_convert_bvh_with_fps_override(tmp_path):
    out = tmp_path / "daz.bvh"
    assert main(["convert", str(require_path(MOCAP / "bvh" / "cmu_60_10_daz.bvh")), str(out),
                 "--fps", "60"]) == 0
    m = load_motion(out)
    assert m.fps == 60.0 and m.n_frames == 1198 and m.skeleton.unit == 0.01


def test_convert_rejects_other_outputs_and_bad_inputs(tmp_path, capsys):
    assert main(["convert", str(require_path(CMU / "05_03.amc")), str(tmp_path / "x.csv")]) == 2
    assert "must be a .bvh" in capsys.readouterr().err
    bad = tmp_path / "bad.bvh"
    bad.write_text("HIERARCHY\nROOT a\n{\n  OFFSET 0 0\n")
    assert main(["convert", str(bad), str(tmp_path / "y.bvh")]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:" in err and err.count("\n") == 1
    assert not (tmp_path / "y.bvh").exists()


def test_options_of_the_other_format_are_refused(tmp_path, capsys):
    # --asf with a BVH was ignored without a word (--unit/--up with an AMC already failed).
    daz = require_path(MOCAP / "bvh" / "cmu_60_10_daz.bvh")
    asf = require_path(CMU / "60.asf")
    assert main(["convert", str(daz), str(tmp_path / "y.bvh"), "--asf", str(asf)]) == 2
    err = capsys.readouterr().err
    assert f"{daz}: asf= applies to AMC files" in err and err.count("\n") == 1
    assert not (tmp_path / "y.bvh").exists()
    assert main(["info", str(daz), "--asf", str(asf)]) == 2
    assert "applies to AMC files" in capsys.readouterr().err
    assert main(["info", str(require_path(CMU / "60_10.amc")), "--up", "z"]) == 2
    assert "applies to BVH files" in capsys.readouterr().err


def test_info_text_and_json(capsys):
    amc = require_path(CMU / "60_10.amc")
    assert main(["info", str(amc), "--fps", "60"]) == 0
    text = capsys.readouterr().out
    assert "AMC" in text and "1197 at 60 fps" in text and "height" in text
    assert main(["info", str(amc), "--fps", "60", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["format"] == "amc" and info["frames"] == 1197 and info["fps"] == 60.0
    assert info["joints"] == 31 and info["seconds"] == pytest.approx(19.95)
    assert 1.4 < info["height_m"] < 2.0


def test_info_bvh_json(capsys):
    daz = require_path(MOCAP / "bvh" / "cmu_60_10_daz.bvh")
    assert main(["info", str(daz), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["format"] == "bvh" and info["fps"] == 120.0 and info["joints"] == 43
    assert info["seconds"] == pytest.approx(1198 / 120)
    assert main(["info", str(daz), "--json", "--unit", "0.0254"]) == 0
    inch = json.loads(capsys.readouterr().out)
    assert inch["height_m"] == pytest.approx(info["height_m"] * 2.54)


def test_info_errors_are_one_line(tmp_path, capsys):
    assert main(["info", str(tmp_path / "missing.amc")]) == 2
    assert capsys.readouterr().err.count("\n") == 1
    assert main(["info", str(require_path(CMU / "05_03.amc")), "--unit", "inches"]) == 2
    assert "unit" in capsys.readouterr().err
    for fps in ("0", "-5", "nan", "inf", "1e-300"):
        assert main(["info", str(CMU / "05_03.amc"), "--fps", fps]) == 2, fps
        err = capsys.readouterr().err
        assert "--fps: must be a number in [0.01, 10000]" in err and err.count("\n") == 1


def test_amc_rate_comes_from_the_registry_without_fps(tmp_path, capsys):
    amc = require_path(CMU / "60_10.amc")
    assert main(["info", str(amc), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["fps"] == 60.0 and info["fps_source"] == "registry"
    assert info["seconds"] == pytest.approx(1197 / 60)
    out = tmp_path / "60_10.bvh"
    assert main(["convert", str(amc), str(out)]) == 0
    assert load_motion(out).fps == 60.0
    capsys.readouterr()
    # An AMC clip the registry does not know: 120 fps, said so.
    lines = (CMU / "05_03.amc").read_text().splitlines(keepends=True)
    clip = tmp_path / "77_01.amc"
    clip.write_text("".join(lines[:lines.index("31\n")]))
    (tmp_path / "77.asf").write_bytes((CMU / "05.asf").read_bytes())
    assert main(["info", str(clip), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["fps"] == 120.0 and info["fps_source"] == "default" and info["frames"] == 30
    assert main(["convert", str(clip), str(tmp_path / "77_01.bvh")]) == 0
    assert "assuming 120 fps" in capsys.readouterr().err


# --- dancegraph library check ------------------------------------------------------------

def _mixed(tmp_path):
    import shutil

    tmp_path.mkdir()
    for f in ("05.asf", "05_01.amc"):
        shutil.copyfile(require_path(CMU / f), tmp_path / f)
    bandai = require_path(MOCAP / "bvh" / "bandai_namco" / "dataset-1_walk_normal_001.bvh")
    shutil.copyfile(bandai, tmp_path / bandai.name)
    return tmp_path


def test_library_check_json_and_sheet(tmp_path, capsys):
    lib = _mixed(tmp_path / "lib")
    sheet = tmp_path / "sheet.png"
    assert main(["library", "check", str(lib), "--json", "--sheet", str(sheet)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["status"] == 0 and out["reference"] == "05.asf"
    clips = {c["clip"]: c for c in out["clips"]}
    assert set(clips) == {"05_01", "dataset-1_walk_normal_001"}
    b = clips["dataset-1_walk_normal_001"]
    assert b["format"] == "bvh" and b["unit_m"] == 0.01 and b["up"] == "y"
    assert b["unit_rule"].startswith("standing frame")
    assert 1.55 < b["height_m"] < 1.75 and b["root_travel_m"] > 5
    assert b["roles_unmapped"] == [] and b["roles_mapped"]["left_knee"] == "LowerLeg_L (name)"
    assert b["retargeting"] == "semantic" and b["fps"] == 30.0 and b["fps_source"] == "header"
    assert 0.5 < b["contact_share"] <= 1.0 and b["usable"]
    assert clips["05_01"]["fps_source"] == "registry"
    from PIL import Image

    with Image.open(sheet) as im:
        assert im.size[1] == 2 * 190 and im.size[0] > 4 * 150
    # refuses to overwrite the sheet
    assert main(["library", "check", str(lib), "--sheet", str(sheet)]) == 2


def test_library_check_flags_a_wrong_unit(tmp_path, capsys):
    lib = _mixed(tmp_path / "lib")
    (lib / "library.json").write_text(
        '{"clips": [{"file": "dataset-1_walk_normal_001.bvh", "unit": "inch"}]}')
    assert main(["library", "check", str(lib)]) == 1
    text = capsys.readouterr().out
    assert "SUSPICIOUS" in text and "outside 1.2-2.2 m" in text


def test_library_check_errors(tmp_path, capsys):
    assert main(["library", "check", str(tmp_path / "missing")]) == 2
    assert "not found" in capsys.readouterr().err
    (tmp_path / "bad.bvh").write_text("HIERARCHY\nROOT a\n{\n")
    assert main(["library", "check", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "bad.bvh" in err and err.count("\n") == 1


def test_library_check_names_the_subfolders_it_does_not_read(capsys):
    """The shared ``mocap/bvh`` folder holds one clip and a ``bandai_namco/`` subfolder of
    clips: a library is one folder, so ``library check`` says the subfolder is not read
    (it listed one clip and nothing else)."""
    folder = require_path(MOCAP / "bvh")
    n = len(list((folder / "bandai_namco").glob("*.bvh")))
    assert main(["library", "check", str(folder)]) in (0, 1)
    out = capsys.readouterr().out
    assert f"bandai_namco/: NOT READ ({n} clip file(s) in a subfolder" in out
    assert main(["library", "check", str(folder), "--json"]) in (0, 1)
    got = json.loads(capsys.readouterr().out)
    assert got["subfolders_not_read"] == [{"folder": "bandai_namco", "clip_files": n}]
    assert [c["file"] for c in got["clips"]] == ["cmu_60_10_daz.bvh"]
    assert main(["library", "check", str(folder / "bandai_namco"), "--json"]) in (0, 1)
    assert json.loads(capsys.readouterr().out)["subfolders_not_read"] == []
