"""The torch-free names agree with the registries, and the Snakefile's imports stay torch-free."""

import re
import subprocess
import sys

from conftest import ROOT

from einexus.events import REPRESENTATIONS
from einexus.models.reconstruction import RECONSTRUCTION_METHODS
from einexus.models.registry import ARCHITECTURES
from einexus.names import (
    BASELINE_DISPLAY_NAMES,
    BASELINES,
    EXTRACTOR_DISPLAY_NAMES,
    EXTRACTORS,
    REPRESENTATION_NAMES,
    TRAINABLE_BASELINES,
)


def test_the_names_are_the_registries_keys():
    assert EXTRACTORS == tuple(ARCHITECTURES) == tuple(EXTRACTOR_DISPLAY_NAMES)
    assert sorted(BASELINES) == sorted(RECONSTRUCTION_METHODS) == sorted(BASELINE_DISPLAY_NAMES)
    assert {name: cls.display_name for name, cls in RECONSTRUCTION_METHODS.items()} == BASELINE_DISPLAY_NAMES
    assert set(TRAINABLE_BASELINES) == set(BASELINES) - {"firenet"}
    assert sorted(REPRESENTATION_NAMES) == sorted(REPRESENTATIONS)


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
