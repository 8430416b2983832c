"""The real lab elbow logs as the tests read them: paths, the ROS column map, the CLI's
elbow-only arguments (one place for test_identify_*, test_predict)."""

from __future__ import annotations

import json
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
#: the project's copy of one shared log (examples/data), and the shared logs beside the
#: checkout (../shared/data/lab_elbow: the tests that need them skip without them)
LAB_PRES4 = REPO / "examples" / "data" / "lab_elbow_pres4step.csv.gz"
SHARED = REPO.parent / "shared" / "data" / "lab_elbow"
LAB_COLUMNS = {"q2_rad": "/joint_states/position[3]", "pdes3_bar": "/joint_states/effort[6]",
               "pdes4_bar": "/joint_states/effort[7]"}
#: ``--map``/``--time-col-of`` for the ROS-exported CSV (a time column per signal)
LAB_ARGS = [a for sig, col in LAB_COLUMNS.items()
            for a in ("--map", f"{sig}={col}_y", "--time-col-of", f"{sig}={col}_x")]
ELBOW = ["--joint", "elbow", "--hold", "shoulder=0"]


def cli_json(result) -> dict:
    """The JSON document a CliRunner result printed on stdout."""
    text = getattr(result, "stdout", None) or result.output
    return json.loads(text[text.index("{"):text.rindex("}") + 1])
