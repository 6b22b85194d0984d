"""Bad inputs fail with one line naming the file and the key, exit status 2, and leave no output behind."""

from __future__ import annotations

import copy
import json
import os
import shutil
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import h5py
import numpy as np
import pytest
import yaml
from conftest import ROOT

from einexus.config import resolve
from einexus.data import mvsec
from einexus.data.simulator import SimulatorParams
from einexus.data.synthetic import CameraSpec, SequenceSpec, synthesize_sequence, synthetic_calibration
from einexus.errors import ConfigError

SEQ = "indoor_flying1"
DATA = f"{SEQ}_data.hdf5"
GT = f"{SEQ}_gt.hdf5"
CAMCHAIN = "camchain-imucam-indoor_flying.yaml"
X_MAP = "indoor_flying_left_x_map.txt"
PARAMS = json.dumps({"seed": 0, "mvsec": {"source": "synthetic", "crop": {}}})


def _rewrite_h5(path: Path, key: str, value: np.ndarray | None) -> None:
    """Rewrite ``path`` with dataset ``key`` replaced by ``value``, or dropped where ``value`` is None."""
    with h5py.File(path, "r") as f:
        names: list[str] = []
        f.visit(names.append)
        datasets = {name: f[name][()] for name in names if isinstance(f[name], h5py.Dataset)}
    if value is None:
        del datasets[key]
    else:
        datasets[key] = value
    path.unlink()
    with h5py.File(path, "w") as f:
        for name, data in datasets.items():
            f.create_dataset(name, data=data)


def _events(d: Path) -> np.ndarray:
    with h5py.File(d / DATA, "r") as f:
        return f[mvsec.EVENTS][()]


def _truncate(d: Path) -> None:
    path = d / DATA
    os.truncate(path, path.stat().st_size // 2)


def _corrupt(d: Path) -> None:
    with open(d / DATA, "r+b") as f:
        f.write(np.random.default_rng(0).integers(0, 256, 512, dtype=np.uint8).tobytes())


def _events_3_columns(d: Path) -> None:
    _rewrite_h5(d / DATA, mvsec.EVENTS, _events(d)[:, :3])


def _events_unsorted(d: Path) -> None:
    ev = _events(d)
    ev[:, 2] = ev[::-1, 2]
    _rewrite_h5(d / DATA, mvsec.EVENTS, ev)


def _polarity_01(d: Path) -> None:
    ev = _events(d)
    ev[:, 3] = ev[:, 3] > 0
    _rewrite_h5(d / DATA, mvsec.EVENTS, ev)


def _edit_camchain(d: Path, edit) -> None:
    path = d / CAMCHAIN
    doc = yaml.safe_load(path.read_text())
    edit(doc["cam0"])
    path.write_text(yaml.safe_dump(doc, sort_keys=False))


def _pose_scaled(d: Path) -> None:
    with h5py.File(d / GT, "r+") as f:
        f[mvsec.POSE][3, :3, :3] *= 2.0


def _x_map_cut(d: Path) -> None:
    path = d / X_MAP
    np.savetxt(path, np.loadtxt(path)[:, :-1], fmt="%.6f")


# name -> (inject the fault into the case directory, offending file, what the line must also name)
FAULTS = {
    "data_truncated": (_truncate, DATA, "truncated"),
    "data_corrupt": (_corrupt, DATA, "not a readable HDF5 file"),
    "gt_missing_pose": (lambda d: _rewrite_h5(d / GT, mvsec.POSE, None), GT, f"'{mvsec.POSE}'"),
    "events_3_columns": (_events_3_columns, DATA, f"'{mvsec.EVENTS}'"),
    "events_unsorted": (_events_unsorted, DATA, f"'{mvsec.EVENTS}' timestamps are not sorted"),
    "polarity_01": (_polarity_01, DATA, f"'{mvsec.EVENTS}' polarity"),
    "camchain_no_intrinsics": (
        lambda d: _edit_camchain(d, lambda cam: cam.pop("intrinsics")),
        CAMCHAIN,
        "'cam0.intrinsics'",
    ),
    "camchain_radtan": (
        lambda d: _edit_camchain(d, lambda cam: cam.update(distortion_model="radtan")),
        CAMCHAIN,
        "'cam0.distortion_model' is 'radtan'",
    ),
    "camchain_intrinsics_3": (
        lambda d: _edit_camchain(d, lambda cam: cam.update(intrinsics=cam["intrinsics"][:3])),
        CAMCHAIN,
        "'cam0.intrinsics' has shape (3,)",
    ),
    "x_map_shape": (_x_map_cut, X_MAP, "(48, 63)"),
    "pose_not_rotation": (_pose_scaled, GT, f"'{mvsec.POSE}[3]' is not a rotation"),
    "data_missing": (lambda d: (d / DATA).unlink(), DATA, "file not found"),
}


def _rectify(case: Path) -> subprocess.CompletedProcess:
    """``einexus rectify`` on the inputs in ``case``, writing to ``case/out``, as Snakemake runs it."""
    env = {**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{case / 'mlflow.db'}"}
    env["PATH"] = f"{Path(sys.executable).parent}{os.pathsep}{env.get('PATH', '')}"
    out = case / "out"
    cmd = [
        "einexus",
        "rectify",
        "--params",
        PARAMS,
        "--sequence",
        SEQ,
        "--data",
        str(case / DATA),
        "--gt",
        str(case / GT),
        "--calib-dir",
        str(case),
        "--out",
        str(out / "out.h5"),
        "--run-id",
        str(out / "out.h5.run_id"),
    ]
    return subprocess.run(cmd, capture_output=True, text=True, env=env, cwd=case, timeout=300)


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> dict[str, tuple[Path, subprocess.CompletedProcess]]:
    """One valid small MVSEC input set, rectified as is and once per fault; the runs go in parallel."""
    good = tmp_path_factory.mktemp("good")
    files = mvsec.CalibrationFiles.in_dir(good, "indoor_flying")
    mvsec.write_calibration(files, synthetic_calibration(CameraSpec(width=64, height=48)))
    sim = SimulatorParams(step_quantile=0.995, min_step_s=1e-4, contrast_pos=0.3, contrast_neg=0.3)
    spec = SequenceSpec(seed=0, duration_s=1.0, simulator=sim)
    synthesize_sequence(spec, mvsec.read_calibration(files), good / DATA, good / GT)
    results = {"good": (good, _rectify(good))}  # also creates the MLflow store that every case copies
    cases = {}
    for name, (inject, _, _) in FAULTS.items():
        case = tmp_path_factory.mktemp(name)
        for path in good.iterdir():
            if path.is_file():
                shutil.copy(path, case / path.name)
        inject(case)
        cases[name] = case
    with ThreadPoolExecutor(max_workers=max(2, os.cpu_count() or 2)) as pool:
        procs = pool.map(_rectify, cases.values())
        results.update({name: (case, proc) for (name, case), proc in zip(cases.items(), procs, strict=True)})
    return results


def test_good_inputs_rectify(runs):
    case, proc = runs["good"]
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (case / "out/out.h5").is_file() and (case / "out/out.h5.run_id").read_text().strip()
    with h5py.File(case / "out/out.h5", "r") as f:
        assert f["events/t"].shape[0] > 0 and f["images/data"].shape[1:] == (48, 64)


@pytest.mark.parametrize("fault", list(FAULTS))
def test_bad_input_is_one_line(runs, fault):
    case, proc = runs[fault]
    _, filename, detail = FAULTS[fault]
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "Traceback" not in proc.stderr
    lines = [line for line in proc.stderr.splitlines() if line.strip()]
    assert lines, "nothing on stderr"
    last = lines[-1]
    assert last.startswith("einexus rectify: error: "), last
    assert str(case / filename) in last, last
    assert detail in last, last
    out = case / "out"
    assert not (out / "out.h5").exists() and not (out / "out.h5.run_id").exists()
    assert not list(out.glob(".out.h5.*.tmp"))


@pytest.fixture(scope="module")
def base_config() -> dict:
    config = yaml.safe_load((ROOT / "config.yaml").read_text())
    config["preset"] = "quick"
    return config


def _set(config: dict, key: str, value) -> dict:
    config = copy.deepcopy(config)
    *parents, leaf = key.split(".")
    node = config
    for part in parents:
        node = node[part]
    node[leaf] = value
    return config


@pytest.mark.parametrize(
    ("key", "value", "named"),
    [
        ("synthetic.camera.width", 5, "synthetic.camera.width"),
        ("mvsec.source", "foo", "mvsec.source"),
        ("synthetic.simulator.colour", 1, "synthetic.simulator.colour"),
        ("benchmark.mvsec.overlap_min", 0.8, "benchmark.mvsec.overlap_min"),
        ("ec.dt_ms", 40.5, "ec.dt_ms"),
        ("ec.extractors", ["sift"], "ec.extractors.0"),
        ("ec.lfd_crop", {"pooled": 64}, "ec.lfd_crop.full_resolution"),
        ("lfd.crop", {"pooled": 64, "full_resolution": 48, "sift": 96}, "lfd.crop.sift"),
        ("lfd.views", {"pooled": 64, "full_resolution": 48, "disk": 0}, "lfd.views.disk"),
    ],
)
def test_bad_config_is_one_line(base_config, key, value, named):
    schema = ROOT / "workflow/schemas/config.schema.yaml"
    resolve(base_config, schema)  # the unchanged config is valid
    with pytest.raises(ConfigError) as err:
        resolve(_set(base_config, key, value), schema)
    text = str(err.value)
    assert "\n" not in text and f"'{named}'" in text, text


@pytest.mark.parametrize("preset", sorted(yaml.safe_load((ROOT / "config.yaml").read_text())["presets"]))
def test_student_dilations_validate_in_every_preset(base_config, preset):
    from einexus.models.event_extractor import EventExtractor

    merged = resolve({**base_config, "preset": preset}, ROOT / "workflow/schemas/config.schema.yaml")
    dilations = merged["lfd"]["student"]["dilations"]
    assert dilations == {"disk": [[1, 1], [1, 1], [2, 4], [8, 2]]}
    student = EventExtractor(4, stride=1, stage_channels=(4, 4, 8), dilations=dilations["disk"])
    assert student.dilations == ((1, 1), (1, 1), (2, 4), (8, 2))  # what the schema lets in, the model takes


@pytest.mark.parametrize(
    ("value", "named", "problem"),
    [
        ({"disk": [[1, 1], [1, 1], [2, 4]]}, "lfd.student.dilations.disk", "is too short"),
        ({"disk": [[1, 1], [1, 1], [2, 4], [8]]}, "lfd.student.dilations.disk.3", "is too short"),
        ({"disk": [[1, 1], [1, 1], [2, 4], [8, 0]]}, "lfd.student.dilations.disk.3.1", "the minimum"),
        ({"disk": [[1, 1], [1, 1], [2, 4], [8, 2.5]]}, "lfd.student.dilations.disk.3.1", "not of type"),
        ({"sift": [[1, 1], [1, 1], [2, 4], [8, 2]]}, "lfd.student.dilations.sift", "is not a known key"),
        ([[1, 1], [1, 1], [2, 4], [8, 2]], "lfd.student.dilations", "not of type 'object'"),
    ],
)
def test_bad_student_dilations_are_one_line(base_config, value, named, problem):
    schema = ROOT / "workflow/schemas/config.schema.yaml"
    with pytest.raises(ConfigError) as err:
        resolve(_set(base_config, "lfd.student.dilations", value), schema)
    text = str(err.value)
    assert "\n" not in text and f"'{named}'" in text and problem in text, text


def test_student_dilations_are_required(base_config):
    config = copy.deepcopy(base_config)
    del config["lfd"]["student"]["dilations"]
    with pytest.raises(ConfigError, match="'lfd.student.dilations' is missing"):
        resolve(config, ROOT / "workflow/schemas/config.schema.yaml")


@pytest.mark.parametrize("preset", ["quick", "paper"])
def test_ec_jobs_see_ecs_window_top_k_and_crops_and_nothing_else_changes(base_config, preset):
    from einexus.config import ec_view

    merged = resolve({**base_config, "preset": preset}, ROOT / "workflow/schemas/config.schema.yaml")
    view = ec_view(merged)
    assert view["lfd"]["dt_ms"] == 40 and view["lfd"]["ablations"]["dt_ms"] == [40]
    assert view["evaluation"]["k"] == merged["ec"]["k"] == 512
    assert view["evaluation"]["similarity"]["infer_dt_ms"] == [40]
    expected_crop = merged["lfd"]["crop"] if preset == "quick" else {"pooled": 160, "full_resolution": 160}
    assert view["lfd"]["crop"] == expected_crop
    changed = {("lfd", "dt_ms"), ("lfd", "ablations"), ("lfd", "crop"), ("evaluation", "k"),
               ("evaluation", "similarity")}  # fmt: skip
    for section in merged:
        for key in merged[section] if isinstance(merged[section], dict) else []:
            if (section, key) not in changed:
                assert view[section][key] == merged[section][key], (section, key)
    assert view["evaluation"]["similarity"]["num_frames"] == merged["evaluation"]["similarity"]["num_frames"]
    assert merged["lfd"]["dt_ms"] == 400  # the MVSEC config itself is untouched
