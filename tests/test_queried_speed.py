"""experiments/queried_speed.py: the per-session speeds it reports are those of the segments stored in the labels."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from sb3_lemur.preferences.datasets import PreferenceDataset
from sb3_lemur.preferences.segments import SegmentBatch

SCRIPT = Path(__file__).resolve().parents[1] / "experiments" / "queried_speed.py"


def segments(speeds: list[float], horizon: int = 4, obs_dim: int = 3) -> SegmentBatch:
    """Segments whose observation entry 1 is the given speed at every step (other entries random)."""
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(len(speeds), horizon, obs_dim)).astype(np.float32)
    obs[:, :, 1] = np.asarray(speeds, dtype=np.float32)[:, None]
    return SegmentBatch(observations=obs, actions=np.zeros((len(speeds), horizon, 2), np.float32), next_observations=obs)


def test_each_session_reports_the_mean_and_share_of_its_own_segments(tmp_path, capsys, monkeypatch, load_script) -> None:
    run = tmp_path / "run"
    dataset = PreferenceDataset.open_or_create(run / "preferences" / "A", "A", obs_dim=3, action_dim=2, segment_length=4)
    dataset.append(segments([0.0, 0.5]), segments([0.2, 0.1]), np.array([1.0, 0.0]), step=0)
    dataset.append(segments([2.0, 3.0]), segments([0.0, 1.5]), np.array([0.0, 1.0]), step=5000)
    script = load_script(SCRIPT)
    monkeypatch.setattr("sys.argv", ["queried_speed.py", str(run), "--index", "1", "--threshold", "1.0"])
    script.main()
    summary = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    first, second = summary[str(run)]["A"]
    assert (first["step"], second["step"]) == (0, 5000)
    assert np.isclose(first["mean"], 0.2) and first["share_above"] == 0.0 and np.isclose(first["max"], 0.5)
    assert np.isclose(second["mean"], 1.625) and second["share_above"] == 0.75 and np.isclose(second["max"], 3.0)
