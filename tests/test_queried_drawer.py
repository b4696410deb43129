"""experiments/queried_drawer.py: the per-session drawer figures it reports are those of the segments in the labels."""

from __future__ import annotations

import json
import runpy
from pathlib import Path

import numpy as np

from sb3_lemur.preferences.datasets import PreferenceDataset
from sb3_lemur.preferences.segments import SegmentBatch

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "queried_drawer.py"
GOAL_Y = 0.74


def segments(handle_y: list[list[float]], hand: tuple[float, float, float] = (0.0, 0.6, 0.2)) -> SegmentBatch:
    """Drawer-Close-shaped segments (39-dim observations) with the given handle y per step and a fixed hand."""
    y = np.asarray(handle_y, dtype=np.float32)
    obs = np.zeros((*y.shape, 39), dtype=np.float32)
    obs[..., 0:3] = hand
    obs[..., 5] = y
    obs[..., 37] = GOAL_Y
    return SegmentBatch(observations=obs, actions=np.zeros((*y.shape, 4), np.float32), next_observations=obs)


def test_each_session_reports_closed_and_closing_segments_and_the_hand_near_a_point(tmp_path, capsys, monkeypatch):
    run = tmp_path / "run"
    dataset = PreferenceDataset.open_or_create(run / "preferences" / "A", "A", obs_dim=39, action_dim=4, segment_length=3)
    open_, closing, closed = [0.58, 0.58, 0.58], [0.60, 0.66, 0.70], [0.72, 0.73, 0.73]
    dataset.append(segments([open_, open_]), segments([open_, closing]), np.array([1.0, 0.0]), step=0)
    far = (-0.42, 0.85, 0.12)
    dataset.append(segments([closed], hand=far), segments([open_], hand=far), np.array([1.0]), step=5000)
    monkeypatch.setattr("sys.argv", ["queried_drawer.py", str(run), "--near=-0.42,0.85,0.12"])
    runpy.run_path(str(SCRIPT), run_name="__main__")
    first, second = json.loads(capsys.readouterr().out.strip().splitlines()[-1])[str(run)]["A"]
    assert (first["step"], first["queries"], second["step"], second["queries"]) == (0, 2, 5000, 1)
    # The queries drawn at step 0: four segments, one closes (0.70 is within 0.055 of 0.74 at its last step only).
    assert first["closed"] == 0.25 and first["closing"] == 0.25 and np.isclose(first["closed_states"], 1 / 12)
    assert first["near"] == 0 and first["near_closed"] == 0
    # The query drawn at step 5000: one of two segments is closed throughout, none closes; the hand is at the point
    # in all six states.
    assert second["closed"] == 0.5 and second["closing"] == 0.0 and np.isclose(second["closed_states"], 0.5)
    assert second["near"] == 6 and second["near_closed"] == 3
