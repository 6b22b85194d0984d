"""The command line wins over the preset at any depth, typed as YAML; a missing weights file is one line."""

from __future__ import annotations

import json
import re

import pytest
import yaml
from conftest import ROOT, run_snakemake, smoke_workdir

from einexus.config import check_weight_files, command_line_config, resolve, typed_overrides
from einexus.errors import ConfigError

SCHEMA = ROOT / "workflow/schemas/config.schema.yaml"


@pytest.fixture(scope="module")
def base_config() -> dict:
    return yaml.safe_load((ROOT / "config.yaml").read_text())


def test_nested_command_line_strings_are_typed_as_yaml():
    typed = typed_overrides({"seed": 1, "evaluation": {"k": "64", "count_failures": "true", "x": "[1, 2]"}})
    assert typed == {"seed": 1, "evaluation": {"k": 64, "count_failures": True, "x": [1, 2]}}
    assert typed_overrides({"mvsec": {"url": "http://127.0.0.1:9/a"}}) == {
        "mvsec": {"url": "http://127.0.0.1:9/a"}
    }


def test_configfile_values_are_kept_as_written_and_config_values_win(tmp_path):
    """A ``--configfile`` is YAML already: its quoted strings stay strings ("on" is no boolean there)."""
    overlay = tmp_path / "overlay.yaml"
    overlay.write_text('mvsec: {url: "on"}\nevaluation: {k: 32, border: 2}\n')
    merged = command_line_config([overlay], {"evaluation": {"k": "48"}})
    assert merged == {"mvsec": {"url": "on"}, "evaluation": {"k": 48, "border": 2}}


def test_an_override_wins_over_the_preset_and_keeps_the_presets_other_keys(base_config):
    smoke = resolve({**base_config, "preset": "smoke"}, SCHEMA)
    config = {**base_config, "preset": "smoke"}
    merged = resolve(config, SCHEMA, overrides=command_line_config([], {"evaluation": {"k": "48"}}))
    assert smoke["evaluation"]["k"] != 48 and merged["evaluation"]["k"] == 48
    assert merged["evaluation"]["similarity"] == smoke["evaluation"]["similarity"]  # the preset's, kept
    assert merged["synthetic"] == smoke["synthetic"]


def test_a_bad_override_of_a_preset_value_is_refused(base_config):
    with pytest.raises(ConfigError, match=r"'evaluation.k' is invalid: -5 is less than the minimum of 1"):
        resolve(
            {**base_config, "preset": "smoke"},
            SCHEMA,
            overrides=command_line_config([], {"evaluation": {"k": "-5"}}),
        )


def test_a_missing_weights_file_names_its_key_and_path(base_config, tmp_path):
    config = resolve({**base_config, "preset": "smoke"}, SCHEMA)
    check_weight_files(config)  # null, bundled: and download are no files
    config["extractors"]["superpoint"]["weights"] = str(tmp_path / "nope.pth")
    expected = rf"'extractors.superpoint.weights' names {tmp_path}/nope.pth, which is not a file"
    with pytest.raises(ConfigError, match=expected):
        check_weight_files(config)
    (tmp_path / "nope.pth").write_bytes(b"x")
    check_weight_files(config)
    config["lightglue"]["official"]["disk"] = str(tmp_path / "lg.pth")
    with pytest.raises(ConfigError, match="'lightglue.official.disk'"):
        check_weight_files(config)


def _job_params(stdout: str, command: str) -> list[dict]:
    """The --params JSON of every planned ``einexus <command>`` job in a dry run's printed shell commands."""
    pattern = rf"einexus (?:--threads \d+ )?{command} --params '([^']*)'"
    return [json.loads(found) for found in re.findall(pattern, stdout)]


def _dry_run(tmp_path, *config: str):
    work = smoke_workdir(tmp_path / "work")
    return run_snakemake(work, "results/table_rpe.csv", flags=("-n", "-p"), config=config)


def test_a_nested_number_on_the_command_line_reaches_the_jobs(tmp_path):
    proc = _dry_run(tmp_path, "evaluation={min_matches: 8}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    params = _job_params(proc.stdout + proc.stderr, "rpe")
    assert params and {p["evaluation"]["min_matches"] for p in params} == {8}


def test_a_nested_value_that_the_preset_sets_is_the_command_lines(tmp_path):
    smoke_k = yaml.safe_load((ROOT / "config.yaml").read_text())["presets"]["smoke"]["evaluation"]["k"]
    assert smoke_k != 64
    proc = _dry_run(tmp_path, "evaluation={k: 64}")
    assert proc.returncode == 0, proc.stderr[-3000:]
    params = _job_params(proc.stdout + proc.stderr, "rpe")
    assert params and {p["evaluation"]["k"] for p in params} == {64}


def test_a_bad_nested_value_is_one_line_before_any_job(tmp_path):
    proc = _dry_run(tmp_path, "evaluation={k: -5}")
    assert proc.returncode != 0
    errors = [line for line in proc.stderr.splitlines() if line.startswith("einexus")]
    expected = "einexus: config: config key 'evaluation.k' is invalid: -5 is less than the minimum of 1"
    assert errors == [expected]


def test_a_weights_path_that_does_not_exist_stops_the_run_with_one_line(tmp_path):
    proc = _dry_run(tmp_path, "extractors={superpoint: {weights: /nope.pth}}")
    assert proc.returncode != 0
    errors = [line for line in proc.stderr.splitlines() if line.startswith("einexus")]
    key = "extractors.superpoint.weights"
    expected = f"einexus: config: config key '{key}' names /nope.pth, which is not a file"
    assert errors == [expected]


def test_a_new_seed_retrains_an_image_extractor_with_no_file_to_delete(tmp_path):
    """The workflow's own loop: a run, then the same target at another seed. A finished training keeps no
    resume checkpoint, so the second run trains afresh instead of refusing the first run's checkpoint."""
    work = smoke_workdir(tmp_path / "work")
    target = "models/image/silk.pt"
    first = run_snakemake(work, target)
    assert first.returncode == 0, first.stderr[-3000:]
    assert not (work / "models/image/silk.ckpt").exists()
    again = run_snakemake(work, target, config=("seed=1",))
    assert again.returncode == 0, again.stderr[-3000:]
    assert "rule image_extractor" in again.stderr + again.stdout  # retrained: the seed is in its params
