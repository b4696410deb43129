"""The labelling server in-process (Flask's test client): every endpoint, every bad request, leases, skips, undo."""

from __future__ import annotations

import time

import numpy as np
import pytest

pytest.importorskip("flask")

from sb3_lemur.env_util import make_mo_env  # noqa: E402
from sb3_lemur.human.clips import ClipRenderer, episode_over_card  # noqa: E402
from sb3_lemur.human.log import FeedbackLog  # noqa: E402
from sb3_lemur.human.server import TOKEN_HEADER, create_app  # noqa: E402
from sb3_lemur.human.teacher import HumanTeacher  # noqa: E402
from sb3_lemur.preferences.datasets import PreferenceDataset  # noqa: E402
from sb3_lemur.preferences.segments import SegmentBatch  # noqa: E402

H = 6


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def segments(n: int, offset: float) -> SegmentBatch:
    obs = (np.arange(n * H * 2, dtype=np.float32).reshape(n, H, 2) / (n * H * 2) - 0.5) + offset
    return SegmentBatch(obs, np.zeros((n, H, 2), np.float32), obs + 0.01)


def make_teacher(tmp_path, name: str, n_queries: int, clock: Clock, offset: float = 0.0) -> HumanTeacher:
    teacher = HumanTeacher(name, [0.5, 0.5], lease_timeout_s=60.0, clock=clock)
    teacher.attach(PreferenceDataset.open_or_create(tmp_path / name, name, 2, 2, H))
    teacher.enqueue(segments(n_queries, offset), segments(n_queries, offset + 0.1), step=7)
    return teacher


@pytest.fixture
def setup(tmp_path):
    clock = Clock()
    alice = make_teacher(tmp_path, "alice", 4, clock)
    bob = make_teacher(tmp_path, "bob", 2, clock, offset=0.3)
    renderer = ClipRenderer(lambda: make_mo_env("mo-two-goal-point-v0", render_mode="rgb_array"), fps=10, frame_size=64)
    for teacher in (alice, bob):
        renderer.watch(teacher)
    app = create_app([alice, bob], renderer)
    yield app.test_client(), alice, bob, clock, renderer, tmp_path
    renderer.stop()


def written(tmp_path, name: str) -> tuple[int, int]:
    """(labels on disk, events on disk) of a teacher, read back from its files."""
    return len(PreferenceDataset.open(tmp_path / name)), len(FeedbackLog(tmp_path / name).events())


ENDPOINTS = [
    ("GET", "/", None),
    ("GET", "/api/progress", None),
    ("GET", "/api/next", None),
    ("GET", "/api/queries/0", None),
    ("GET", "/api/clips/0/0", None),
    ("POST", "/api/answer", {"query_id": 0, "label": 1}),
    ("POST", "/api/undo", None),
    ("POST", "/api/release", {"query_id": 0}),
]


@pytest.mark.parametrize("method,path,body", ENDPOINTS)
@pytest.mark.parametrize("token", [None, "wrong", ""])
def test_every_endpoint_refuses_a_missing_or_wrong_token(setup, method, path, body, token):
    client, alice, _, _, _, tmp_path = setup
    alice.answer(1, 0)  # something undo could take back
    url = path if token is None else f"{path}?token={token}"
    response = client.open(url, method=method, json=body)
    assert response.status_code == 403
    assert "token" in response.get_json()["error"]
    assert written(tmp_path, "alice") == (1, 1)
    assert alice.next_query().query_id == 0  # nothing was leased either


@pytest.mark.parametrize("method,path,body", ENDPOINTS)
def test_every_endpoint_answers_the_right_token(setup, method, path, body):
    client, alice, _, _, _, _ = setup
    if path == "/api/undo":
        alice.answer(1, 0)
    response = client.open(f"{path}?token={alice.token}", method=method, json=body)
    assert response.status_code in (200, 202), response.get_data(as_text=True)
    response = client.open(path, method=method, json=body, headers={TOKEN_HEADER: alice.token})
    assert response.status_code in (200, 202, 409)  # the header works too (409: the answer was just given)


def test_page_is_served(setup):
    client, alice, *_ = setup
    page = client.get(f"/?token={alice.token}")
    assert page.status_code == 200 and page.mimetype == "text/html"
    assert b"Left better" in page.data and b"/api/answer" in page.data


def test_next_leases_in_order_and_an_answer_is_on_disk_before_the_reply(setup):
    client, alice, _, clock, _, tmp_path = setup
    first = client.get(f"/api/next?token={alice.token}").get_json()
    assert first["query"]["id"] == 0 and first["progress"]["waiting"] == 4 and first["progress"]["budget"] is None
    second = client.get(f"/api/next?token={alice.token}").get_json()
    assert second["query"]["id"] == 1  # query 0 is leased to the first tab
    clock.now += 2.5
    reply = client.post(f"/api/answer?token={alice.token}", json={"query_id": 0, "label": 1, "time_to_answer_s": 2.4})
    assert reply.status_code == 200
    assert reply.get_json()["progress"] == {
        "teacher": "alice", "labeller": "alice", "labelled": 1, "skipped": 0, "waiting": 3, "budget": None, "fitted": False
    }  # fmt: skip
    dataset = PreferenceDataset.open(tmp_path / "alice")
    assert dataset.labels.tolist() == [1.0] and dataset.query_ids.tolist() == [0]
    event = FeedbackLog(tmp_path / "alice").events()[-1]
    assert event["labeller"] == "alice" and event["query_id"] == 0 and event["label"] == 1.0
    assert event["time_to_answer_s"] == pytest.approx(2.5) and event["client_time_to_answer_s"] == 2.4
    assert event["step_asked"] == 7 and event["weight_used"] == [0.5, 0.5] and event["weight_asked"] is None
    served = [(client.get(f"/api/next?token={alice.token}").get_json()["query"] or {}).get("id") for _ in range(3)]
    assert served == [2, 3, None]  # 1 is still leased to the second tab
    clock.now += 61.0  # every lease ran out: query 0, answered, is never served again
    served = [(client.get(f"/api/next?token={alice.token}").get_json()["query"] or {}).get("id") for _ in range(4)]
    assert served == [1, 2, 3, None]


BAD_ANSWERS = [
    ({"query_id": 99, "label": 1}, 404),
    ({"query_id": 0, "label": 0.3}, 400),
    ({"query_id": 0, "label": 2}, 400),
    ({"query_id": 0, "label": "yes"}, 400),
    ({"query_id": 0, "label": True}, 400),
    ({"query_id": 0, "label": None}, 400),
    ({"query_id": 0, "label": float("nan")}, 400),
    ({"query_id": 0}, 400),
    ({"label": 1}, 400),
    ({"query_id": "0", "label": 1}, 400),
    ({"query_id": 0, "label": 1, "labeller": "mallory"}, 400),
    ({"query_id": 0, "label": 1, "time_to_answer_s": -1}, 400),
    ([0, 1], 400),
]


@pytest.mark.parametrize("body,status", BAD_ANSWERS)
def test_bad_answers_are_refused_and_write_nothing(setup, body, status):
    client, alice, _, _, _, tmp_path = setup
    response = client.post(f"/api/answer?token={alice.token}", json=body)
    assert response.status_code == status
    assert response.get_json()["error"]
    assert written(tmp_path, "alice") == (0, 0)
    assert alice.outstanding() == 4


def test_a_body_that_is_not_json_is_refused(setup):
    client, alice, _, _, _, tmp_path = setup
    response = client.post(f"/api/answer?token={alice.token}", data="query_id=0&label=1")
    assert response.status_code == 400
    assert written(tmp_path, "alice") == (0, 0)


def test_a_replayed_answer_is_refused(setup):
    client, alice, _, _, _, tmp_path = setup
    assert client.post(f"/api/answer?token={alice.token}", json={"query_id": 0, "label": 0}).status_code == 200
    for label in (0, 1, "skip"):
        response = client.post(f"/api/answer?token={alice.token}", json={"query_id": 0, "label": label})
        assert response.status_code == 409 and "already answered" in response.get_json()["error"]
    assert written(tmp_path, "alice") == (1, 1)


def test_a_labeller_sees_and_answers_only_their_own_queries(setup):
    client, alice, bob, _, _, tmp_path = setup
    # Bob has queries 0 and 1; Alice's queries 2 and 3 do not exist for him.
    for path in ("/api/queries/3", "/api/clips/3/0"):
        assert client.get(f"{path}?token={bob.token}").status_code == 404
    assert client.post(f"/api/answer?token={bob.token}", json={"query_id": 3, "label": 1}).status_code == 404
    assert client.post(f"/api/release?token={bob.token}", json={"query_id": 2}).status_code == 404
    # Query 0 of Bob's token is Bob's own query, not Alice's: answering it touches only Bob's dataset.
    assert client.post(f"/api/answer?token={bob.token}", json={"query_id": 0, "label": 1}).status_code == 200
    assert written(tmp_path, "bob") == (1, 1) and written(tmp_path, "alice") == (0, 0)
    shown = PreferenceDataset.open(tmp_path / "bob").observations0[0]
    np.testing.assert_allclose(shown, segments(2, 0.3).observations[0])
    assert client.get(f"/api/progress?token={bob.token}").get_json()["teacher"] == "bob"
    assert client.get(f"/api/next?token={alice.token}").get_json()["query"]["id"] == 0  # Alice's query 0 still waits


def test_a_lease_runs_out_and_a_release_ends_it(setup):
    client, alice, _, clock, _, _ = setup
    ids = [client.get(f"/api/next?token={alice.token}").get_json()["query"]["id"] for _ in range(4)]
    assert ids == [0, 1, 2, 3]
    assert client.get(f"/api/next?token={alice.token}").get_json()["query"] is None
    clock.now += 61.0
    assert client.get(f"/api/next?token={alice.token}").get_json()["query"]["id"] == 0
    assert client.post(f"/api/release?token={alice.token}", json={"query_id": 0}).status_code == 200
    assert client.get(f"/api/next?token={alice.token}").get_json()["query"]["id"] == 0
    assert client.post(f"/api/release?token={alice.token}", json={"query_id": 9}).status_code == 404
    assert client.post(f"/api/release?token={alice.token}", json={"query_id": True}).status_code == 400


def test_tie_is_a_label_skip_is_not_and_undo_takes_answers_back_in_order(setup):
    client, alice, _, _, _, tmp_path = setup

    def answer(query_id, label):
        return client.post(f"/api/answer?token={alice.token}", json={"query_id": query_id, "label": label})

    assert answer(0, 0.5).status_code == 200
    assert answer(1, "skip").status_code == 200
    assert answer(2, 0).status_code == 200
    dataset = PreferenceDataset.open(tmp_path / "alice")
    assert dataset.labels.tolist() == [0.5, 0.0] and dataset.query_ids.tolist() == [0, 2]
    events = FeedbackLog(tmp_path / "alice").events()
    assert [(e["event"], e["query_id"], e["labeller"]) for e in events] == [
        ("label", 0, "alice"), ("skip", 1, "alice"), ("label", 2, "alice")
    ]  # fmt: skip
    assert client.get(f"/api/progress?token={alice.token}").get_json()["skipped"] == 1

    undo = client.post(f"/api/undo?token={alice.token}")
    assert undo.status_code == 200 and undo.get_json()["query_id"] == 2
    assert PreferenceDataset.open(tmp_path / "alice").query_ids.tolist() == [0]
    assert client.get(f"/api/next?token={alice.token}").get_json()["query"]["id"] == 2  # served again, first
    assert client.post(f"/api/undo?token={alice.token}").get_json()["query_id"] == 1  # the skip
    assert client.post(f"/api/undo?token={alice.token}").get_json()["query_id"] == 0
    assert len(PreferenceDataset.open(tmp_path / "alice")) == 0
    response = client.post(f"/api/undo?token={alice.token}")
    assert response.status_code == 409 and "no answer to undo" in response.get_json()["error"]
    assert answer(2, 1).status_code == 200  # an undone query can be answered again
    assert PreferenceDataset.open(tmp_path / "alice").query_ids.tolist() == [2]


def test_clip_not_ready_then_a_webm_video(setup):
    client, alice, _, _, renderer, _ = setup
    response = client.get(f"/api/clips/0/1?token={alice.token}")
    assert response.status_code == 202 and response.get_json()["status"] == "queued"
    assert client.get(f"/api/queries/0?token={alice.token}").get_json()["clips"] == "queued"
    assert client.get(f"/api/clips/0/2?token={alice.token}").status_code == 400
    renderer.start()
    deadline = time.monotonic() + 60
    while client.get(f"/api/queries/0?token={alice.token}").get_json()["clips"] != "ready":
        assert time.monotonic() < deadline, "clips were not rendered within 60 s"
        time.sleep(0.1)
    video = client.get(f"/api/clips/0/1?token={alice.token}")
    assert video.status_code == 200 and video.mimetype == "video/webm"
    assert video.data[:4] == b"\x1a\x45\xdf\xa3"  # EBML: a WebM file
    video.close()


def test_a_resumed_teacher_serves_the_unanswered_queries_and_keeps_the_answered_ones(setup):
    _, alice, _, clock, _, tmp_path = setup
    alice.answer(0, 1)
    alice.answer(1, "skip")
    alice.answer(2, 0)
    alice.undo()
    resumed = HumanTeacher("alice", [0.5, 0.5], clock=clock)
    resumed.attach(PreferenceDataset.open(tmp_path / "alice"))
    assert [q.query_id for q in resumed.unanswered()] == [2, 3]
    assert resumed.progress()["labelled"] == 1 and resumed.progress()["skipped"] == 1
    assert resumed.undo() == 1  # the undo history survives too
    assert resumed.enqueue(segments(1, 0.0), segments(1, 0.1), step=9) == [4]  # ids never repeat


def test_padded_steps_render_as_an_episode_over_card():
    renderer = ClipRenderer(lambda: None, frame_size=64)
    env = make_mo_env("mo-two-goal-point-v0", render_mode="rgb_array")
    env.reset(seed=0)
    observations = np.array([[0.0, -0.6], [0.5, 0.4], [0.5, 0.4]], np.float32)
    frames = renderer.render_segment(env, observations, np.array([False, True, True]))
    card = episode_over_card(64)
    assert frames[0].shape == (64, 64, 3) and not np.array_equal(frames[0], card)
    assert np.array_equal(frames[1], card) and np.array_equal(frames[2], card)
    assert (card != card[0, 0]).any()  # the card has its text on it


def test_a_mujoco_observation_puts_the_renderer_env_in_that_state():
    from sb3_lemur.human.clips import state_setter_for

    live = make_mo_env("mo-halfcheetah-v5")
    observation, _ = live.reset(seed=1)
    for _ in range(5):
        observation, *_ = live.step(live.action_space.sample())
    drawn = make_mo_env("mo-halfcheetah-v5")
    drawn.reset(seed=2)
    state_setter_for(drawn)(drawn.unwrapped, observation)
    np.testing.assert_allclose(drawn.unwrapped._get_obs(), observation, atol=1e-5)


def test_the_absorbing_mask_of_an_early_ended_episode_reaches_the_dataset_and_the_page(tmp_path):
    teacher = HumanTeacher("ann", [0.5, 0.5])
    teacher.attach(PreferenceDataset.open_or_create(tmp_path / "ann", "ann", 2, 2, H))
    first, second = segments(1, 0.0), segments(1, 0.1)
    first.absorbing = np.array([[False] * 4 + [True] * 2])
    teacher.enqueue(first, second, step=3)
    client = create_app([teacher]).test_client()
    assert client.get(f"/api/next?token={teacher.token}").get_json()["query"]["padded"] == [True, False]
    assert client.post(f"/api/answer?token={teacher.token}", json={"query_id": 0, "label": 1}).status_code == 200
    stored = PreferenceDataset.open(tmp_path / "ann")
    assert stored.absorbing0.tolist() == first.absorbing.tolist() and not stored.absorbing1.any()
    resumed = HumanTeacher("ann", [0.5, 0.5])
    resumed.attach(stored)
    assert resumed.query(0).mask("0").tolist() == first.absorbing[0].tolist()
