"""The torch-free names agree with the registries, and the Snakefile's imports stay torch-free."""

import json
import re
import subprocess
import sys

import jsonschema
import pytest
from conftest import ROOT

from einexus.config import expand_names, load_schema
from einexus.events import REPRESENTATIONS
from einexus.models.reconstruction import RECONSTRUCTION_METHODS
from einexus.models.registry import ARCHITECTURES
from einexus.names import (
    BASELINE_DISPLAY_NAMES,
    BASELINES,
    EXTRACTOR_DISPLAY_NAMES,
    EXTRACTOR_SHORT_NAMES,
    EXTRACTORS,
    REPRESENTATION_NAMES,
    TRAINABLE_BASELINES,
    TRAINABLE_EXTRACTORS,
)


def test_the_names_are_the_registries_keys():
    assert (
        EXTRACTORS == tuple(ARCHITECTURES) == tuple(EXTRACTOR_DISPLAY_NAMES) == tuple(EXTRACTOR_SHORT_NAMES)
    )
    assert sorted(BASELINES) == sorted(RECONSTRUCTION_METHODS) == sorted(BASELINE_DISPLAY_NAMES)
    assert {name: cls.display_name for name, cls in RECONSTRUCTION_METHODS.items()} == BASELINE_DISPLAY_NAMES
    assert set(TRAINABLE_BASELINES) == set(BASELINES) - {"firenet"}
    assert sorted(REPRESENTATION_NAMES) == sorted(REPRESENTATIONS)
    assert set(TRAINABLE_EXTRACTORS) < set(EXTRACTORS)


def test_the_schema_takes_its_names_from_names_py():
    """The schema writes ``names.X`` where the names go: once expanded, every list of them is names.py's."""
    schema = load_schema(ROOT / "workflow/schemas/config.schema.yaml")
    jsonschema.Draft7Validator.check_schema(schema)
    assert "names." not in json.dumps(schema)
    definitions = schema["definitions"]
    assert definitions["extractor"]["enum"] == list(EXTRACTORS)
    assert definitions["baseline"]["enum"] == list(BASELINES)
    assert definitions["representation"]["enum"] == list(REPRESENTATION_NAMES)
    extractors = schema["properties"]["extractors"]
    assert extractors["required"] == ["device", *EXTRACTORS, "images", "training", "homography_eval"]
    assert set(EXTRACTORS) < set(extractors["properties"])
    assert set(schema["properties"]["baselines"]["properties"]["weights"]["properties"]) == set(BASELINES)


def test_a_schema_placeholder_names_a_tuple_of_names_py():
    assert expand_names({"enum": ["a", "names.BASELINES"]}) == {"enum": ["a", *BASELINES]}
    for placeholder in ("names.NO_SUCH_NAMES", "names.EXTRACTOR_DISPLAY_NAMES"):
        with pytest.raises(ValueError, match=placeholder):
            expand_names({"properties": {placeholder: {}}})


def test_parsing_the_snakefile_imports_no_heavy_library():
    """Every snakemake call, dry runs included, parses the Snakefile: its imports must not load torch."""
    imports = [
        line
        for wiring in [ROOT / "Snakefile", *sorted((ROOT / "workflow/rules").glob("*.smk"))]
        for line in wiring.read_text().splitlines()
        if re.match(r"(from einexus\S* import |import einexus)", line)
    ]
    assert imports, "no einexus import found in workflow/rules: has the wiring moved?"
    heavy = ("torch", "cv2", "pandas", "kornia", "mlflow")
    probe = "\n".join([*imports, "import sys", f"print([m for m in {heavy!r} if m in sys.modules])"])
    proc = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "[]"
