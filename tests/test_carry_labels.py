"""scripts/carry_infeasible_labels.py: only decided "infeasible" labels of the named earlier model are carried."""

from __future__ import annotations

import json
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "scripts"))

import carry_infeasible_labels as C  # noqa: E402

from reachgrasp.evaluation.feasibility import read_labels  # noqa: E402
from reachgrasp.grasping.autograsp import CONTACT_MODEL  # noqa: E402


def _label(feasible: bool | None, model: str | None, complete: bool = True) -> dict:
    lab = {"scene_hash": "h", "feasible": feasible, "complete": complete}
    if model is not None:
        lab["settings"] = {"contact_model": model, "steps": 40000}
    return lab


def test_carries_only_infeasible_labels_of_the_earlier_model(tmp_path: Path) -> None:
    scenes = {
        "infeasible_earlier": _label(False, "patch-mean"),
        "feasible_earlier": _label(True, "patch-mean"),
        "undecided_earlier": _label(False, "patch-mean", complete=False),
        "infeasible_point_normal": _label(False, None),
        "feasible_now": _label(True, CONTACT_MODEL),
    }
    (tmp_path / "feasibility.json").write_text(json.dumps({"commands": [], "scenes": scenes}))
    assert read_labels(tmp_path) == {"feasible_now": True}
    assert C.main(["--from", "patch-mean", str(tmp_path)]) == 0
    doc = json.loads((tmp_path / "feasibility.json").read_text())
    assert doc["scenes"]["infeasible_earlier"]["carried_from"] == "patch-mean"
    assert doc["scenes"]["infeasible_earlier"]["settings"] == {"contact_model": CONTACT_MODEL, "steps": 40000}
    assert read_labels(tmp_path) == {"feasible_now": True, "infeasible_earlier": False}
    assert doc["commands"][-1].startswith("python scripts/carry_infeasible_labels.py --from patch-mean")


def test_missing_labels_file_is_a_usage_error(tmp_path: Path, capsys) -> None:
    assert C.main(["--from", "patch-mean", str(tmp_path)]) == 2
    assert "no feasibility.json" in capsys.readouterr().err
