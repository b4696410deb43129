"""The labelling server in-process (Flask's test client): every endpoint, every bad request, leases, skips, undo."""

from __future__ import annotations

import ctypes.util
import os
import time
from collections.abc import Callable
from pathlib import Path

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
    """(labels on disk, events on disk) of a teacher, read back from its files (without writing to them)."""
    return (
        len(PreferenceDataset.open(tmp_path / name, read_only=True)),
        len(FeedbackLog(tmp_path / name, read_only=True).events()),
    )


def show(client, teacher: HumanTeacher, clock: Clock, tab: str | None = None) -> int:
    """Lease the next query to a tab, deliver its clips to it (what ``/api/clips`` records), report them loaded and
    let the minimum viewing time pass: the query can be answered from that tab."""
    suffix = "" if tab is None else f"&tab={tab}"
    query_id = client.get(f"/api/next?token={teacher.token}{suffix}").get_json()["query"]["id"]
    for side in "01":
        teacher.clip_sent(query_id, side, tab)
    assert client.post(f"/api/shown?token={teacher.token}{suffix}", json={"query_id": query_id}).status_code == 200
    clock.now += teacher.min_view_s
    return query_id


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
    client, alice, _, clock, _, _ = setup
    if path == "/api/undo":
        alice.answer(1, 0)
    if path == "/api/answer":
        assert show(client, alice, clock) == 0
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
    second = client.get(f"/api/next?token={alice.token}&tab=t2").get_json()
    assert second["query"]["id"] == 1  # query 0 is leased to the first tab
    for side in "01":
        alice.clip_sent(0, side, None)
    assert client.post(f"/api/shown?token={alice.token}", json={"query_id": 0}).get_json() == {"min_view_s": 1.0}
    clock.now += 2.5
    reply = client.post(f"/api/answer?token={alice.token}", json={"query_id": 0, "label": 1, "time_to_answer_s": 2.4})
    assert reply.status_code == 200
    assert reply.get_json()["progress"] == {
        "teacher": "alice", "labeller": "alice", "labelled": 1, "skipped": 0, "waiting": 3, "budget": None, "left": None,
        "seconds_per_answer": 2.5, "fitted": False, "finished": False,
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
    client, alice, _, clock, _, tmp_path = setup
    show(client, alice, clock)
    assert client.post(f"/api/answer?token={alice.token}", json={"query_id": 0, "label": 0}).status_code == 200
    for label in (0, 1, "skip"):
        response = client.post(f"/api/answer?token={alice.token}", json={"query_id": 0, "label": label})
        assert response.status_code == 409 and "already answered" in response.get_json()["error"]
    assert written(tmp_path, "alice") == (1, 1)


def test_a_labeller_sees_and_answers_only_their_own_queries(setup):
    client, alice, bob, clock, _, tmp_path = setup
    # Bob has queries 0 and 1; Alice's queries 2 and 3 do not exist for him.
    for path in ("/api/queries/3", "/api/clips/3/0"):
        assert client.get(f"{path}?token={bob.token}").status_code == 404
    assert client.post(f"/api/answer?token={bob.token}", json={"query_id": 3, "label": 1}).status_code == 404
    assert client.post(f"/api/release?token={bob.token}", json={"query_id": 2}).status_code == 404
    # Query 0 of Bob's token is Bob's own query, not Alice's: answering it touches only Bob's dataset.
    assert show(client, bob, clock) == 0
    assert client.post(f"/api/answer?token={bob.token}", json={"query_id": 0, "label": 1}).status_code == 200
    assert written(tmp_path, "bob") == (1, 1) and written(tmp_path, "alice") == (0, 0)
    shown = PreferenceDataset.open(tmp_path / "bob").observations0[0]
    np.testing.assert_allclose(shown, segments(2, 0.3).observations[0])
    assert client.get(f"/api/progress?token={bob.token}").get_json()["teacher"] == "bob"
    assert client.get(f"/api/next?token={alice.token}&tab=x").get_json()["query"]["id"] == 0  # Alice's 0 still waits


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
    client, alice, _, clock, _, tmp_path = setup

    def answer(query_id, label):
        assert show(client, alice, clock) == query_id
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
    assert client.get(f"/api/next?token={alice.token}&tab=x").get_json()["query"]["id"] == 2  # served again, first
    clock.now += 61.0
    assert client.post(f"/api/undo?token={alice.token}").get_json()["query_id"] == 1  # the skip
    assert client.post(f"/api/undo?token={alice.token}").get_json()["query_id"] == 0
    assert len(PreferenceDataset.open(tmp_path / "alice")) == 0
    response = client.post(f"/api/undo?token={alice.token}")
    assert response.status_code == 409 and "no answer" in response.get_json()["error"]
    assert answer(0, 1).status_code == 200  # an undone query can be answered again
    assert PreferenceDataset.open(tmp_path / "alice").query_ids.tolist() == [0]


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
    # A server without a renderer shows no clips: a label is refused, the teacher's own API stores it.
    assert client.post(f"/api/answer?token={teacher.token}", json={"query_id": 0, "label": 1}).status_code == 409
    teacher.answer(0, 1)
    stored = PreferenceDataset.open(tmp_path / "ann")
    assert stored.absorbing0.tolist() == first.absorbing.tolist() and not stored.absorbing1.any()
    resumed = HumanTeacher("ann", [0.5, 0.5])
    resumed.attach(stored)
    assert resumed.query(0).mask("0").tolist() == first.absorbing[0].tolist()


def rendered(client, teacher: HumanTeacher, query_id: int, timeout: float = 60.0) -> str:
    deadline = time.monotonic() + timeout
    while (state := client.get(f"/api/queries/{query_id}?token={teacher.token}").get_json()["clips"]) in (
        "queued", "rendering"
    ):  # fmt: skip
        assert time.monotonic() < deadline, "clips were not rendered in time"
        time.sleep(0.05)
    return state


def test_clips_of_a_run_in_a_relative_folder_are_served(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # as `python -m sb3_lemur.train -f logs` from the current directory
    teacher = HumanTeacher("ann", [0.5, 0.5])
    teacher.attach(PreferenceDataset.open_or_create(Path("logs") / "ann", "ann", 2, 2, H))
    teacher.enqueue(segments(1, 0.0), segments(1, 0.1), step=3)
    renderer = ClipRenderer(lambda: make_mo_env("mo-two-goal-point-v0", render_mode="rgb_array"), fps=10, frame_size=64)
    client = create_app([teacher], renderer).test_client()
    renderer.watch(teacher)
    renderer.start()
    try:
        assert rendered(client, teacher, 0) == "ready"
        client.get(f"/api/next?token={teacher.token}&tab=a")
        video = client.get(f"/api/clips/0/0?token={teacher.token}&tab=a")
        assert video.status_code == 200 and video.data[:4] == b"\x1a\x45\xdf\xa3"
        video.close()
    finally:
        renderer.stop()


def test_a_label_counts_only_from_the_tab_that_was_sent_both_clips_and_watched_them(setup):
    client, alice, _, clock, renderer, tmp_path = setup
    token = alice.token

    def answer(tab: str, label: float | str = 1):
        return client.post(f"/api/answer?token={token}&tab={tab}", json={"query_id": 0, "label": label})

    assert client.get(f"/api/next?token={token}&tab=a").get_json()["query"]["id"] == 0
    reply = answer("a")
    assert reply.status_code == 409 and reply.get_json()["reason"] == "not_shown"  # never shown: refused
    renderer.start()
    assert rendered(client, alice, 0) == "ready"
    client.get(f"/api/clips/0/0?token={token}&tab=a").close()
    shown = client.post(f"/api/shown?token={token}&tab=a", json={"query_id": 0})
    assert shown.status_code == 409 and shown.get_json()["reason"] == "not_shown"  # one clip only
    client.get(f"/api/clips/0/1?token={token}&tab=b").close()  # delivered to another tab: does not count for a
    assert client.post(f"/api/shown?token={token}&tab=a", json={"query_id": 0}).status_code == 409
    client.get(f"/api/clips/0/1?token={token}&tab=a").close()
    assert client.post(f"/api/shown?token={token}&tab=a", json={"query_id": 0}).status_code == 200
    clock.now += 0.04  # an answer 40 ms after the clips loaded (a held key) does not count
    reply = answer("a")
    assert reply.status_code == 409 and reply.get_json()["reason"] == "too_soon"
    assert answer("b").get_json()["reason"] == "stale"  # a tab that does not hold the lease
    assert written(tmp_path, "alice") == (0, 0)
    clock.now += alice.min_view_s
    assert answer("a").status_code == 200
    assert written(tmp_path, "alice") == (1, 1)
    assert FeedbackLog(tmp_path / "alice", read_only=True).events()[0]["tab"] == "a"


def test_a_clip_that_fails_to_render_refuses_labels_and_accepts_a_skip(tmp_path):
    def broken_env():
        raise RuntimeError("no GL context")

    teacher = HumanTeacher("ann", [0.5, 0.5])
    teacher.attach(PreferenceDataset.open_or_create(tmp_path / "ann", "ann", 2, 2, H))
    teacher.enqueue(segments(1, 0.0), segments(1, 0.1), step=3)
    renderer = ClipRenderer(broken_env, frame_size=64)
    client = create_app([teacher], renderer).test_client()
    renderer.watch(teacher)
    renderer.start()
    try:
        assert client.get(f"/api/next?token={teacher.token}&tab=a").get_json()["query"]["id"] == 0
        assert rendered(client, teacher, 0) == "failed"
        state = client.get(f"/api/queries/0?token={teacher.token}").get_json()
        assert "no GL context" in state["clip_error"]
        assert client.get(f"/api/clips/0/0?token={teacher.token}&tab=a").status_code == 500
        assert client.post(f"/api/shown?token={teacher.token}&tab=a", json={"query_id": 0}).status_code == 409
        for label in (0, 0.5, 1):
            reply = client.post(f"/api/answer?token={teacher.token}&tab=a", json={"query_id": 0, "label": label})
            assert reply.status_code == 409 and reply.get_json()["reason"] == "not_shown"
        assert len(PreferenceDataset.open(tmp_path / "ann", read_only=True)) == 0
        reply = client.post(f"/api/answer?token={teacher.token}&tab=a", json={"query_id": 0, "label": "skip"})
        assert reply.status_code == 200 and teacher.progress()["skipped"] == 1
    finally:
        renderer.stop()


def test_a_stale_tab_gets_a_fresh_query_and_undo_acts_on_its_own_answers(setup):
    client, alice, _, clock, _, tmp_path = setup
    token = alice.token
    assert show(client, alice, clock, tab="a") == 0
    clock.now += 61.0  # tab a's lease runs out; tab b is served query 0 and answers it
    assert show(client, alice, clock, tab="b") == 0
    assert client.post(f"/api/answer?token={token}&tab=b", json={"query_id": 0, "label": 1}).status_code == 200
    progress = client.get(f"/api/progress?token={token}&tab=a&query_id=0").get_json()
    assert progress["holds_query"] is False  # the page learns that its query is gone
    reply = client.post(f"/api/answer?token={token}&tab=a", json={"query_id": 0, "label": 0})
    assert reply.status_code == 409
    # The stale tab is not stuck: it gets the next query and can answer it.
    assert show(client, alice, clock, tab="a") == 1
    assert client.get(f"/api/progress?token={token}&tab=a&query_id=1").get_json()["holds_query"] is True
    # Its undo never takes back tab b's answer.
    undo = client.post(f"/api/undo?token={token}&tab=a")
    assert undo.status_code == 409 and "no answer" in undo.get_json()["error"]
    assert written(tmp_path, "alice") == (1, 1)
    assert client.post(f"/api/answer?token={token}&tab=a", json={"query_id": 1, "label": 0}).status_code == 200
    assert show(client, alice, clock, tab="b") == 2
    assert client.post(f"/api/answer?token={token}&tab=b", json={"query_id": 2, "label": 0.5}).status_code == 200
    undo = client.post(f"/api/undo?token={token}&tab=a")  # tab b answered since: a's undo must wait for b's
    assert undo.status_code == 409 and "another page" in undo.get_json()["error"]
    assert client.post(f"/api/undo?token={token}&tab=b").get_json()["query_id"] == 2
    assert client.post(f"/api/undo?token={token}&tab=a").get_json()["query_id"] == 1
    assert PreferenceDataset.open(tmp_path / "alice", read_only=True).query_ids.tolist() == [0]


def test_a_lease_held_by_an_open_page_is_renewed_and_a_reloaded_page_gets_its_query_back(setup):
    client, alice, _, clock, _, _ = setup
    token = alice.token
    assert client.get(f"/api/next?token={token}&tab=a").get_json()["query"]["id"] == 0
    for _ in range(3):
        clock.now += 50.0
        assert client.get(f"/api/progress?token={token}&tab=a&query_id=0").get_json()["holds_query"] is True
    assert client.get(f"/api/next?token={token}&tab=b").get_json()["query"]["id"] == 1  # 0 is still a's
    assert client.get(f"/api/next?token={token}&tab=a").get_json()["query"]["id"] == 0  # a reload of tab a
    assert client.get(f"/api/progress?token={token}&tab=a&query_id=0&x=1").status_code == 200
    assert client.get(f"/api/next?token={token}&tab=../../x").status_code == 400


class Exploding:
    """A 100 MiB request body that counts what the server reads of it."""

    size = 100 << 20

    def __init__(self) -> None:
        self.position = 0
        self.read_bytes = 0

    def tell(self) -> int:
        return self.position

    def seek(self, offset: int, whence: int = 0) -> int:
        self.position = self.size + offset if whence == 2 else offset
        return self.position

    def read(self, size: int = -1) -> bytes:
        size = self.size - self.position if size < 0 else min(size, self.size - self.position)
        self.read_bytes += size
        self.position += size
        return b" " * size

    readline = read


def test_a_huge_body_is_refused_before_it_is_read_and_a_deeply_nested_one_gets_400(setup):
    client, alice, _, _, _, tmp_path = setup
    stream = Exploding()
    response = client.post(f"/api/answer?token={alice.token}", input_stream=stream, content_type="application/json")
    assert response.status_code == 413 and stream.read_bytes == 0
    nested = '{"query_id": 0, "label": ' + "[" * 100_000 + "]" * 100_000 + "}"
    response = client.post(f"/api/answer?token={alice.token}", data=nested, content_type="application/json")
    assert response.status_code in (400, 413)
    deep = "[" * 5_000 + "]" * 5_000  # under the size limit, deeper than Python's recursion limit
    response = client.post(f"/api/answer?token={alice.token}", data=deep, content_type="application/json")
    assert response.status_code == 400 and response.get_json()["error"]
    assert written(tmp_path, "alice") == (0, 0)


def test_a_reader_beside_a_live_run_never_writes(tmp_path):
    teacher = make_teacher(tmp_path, "ann", 2, Clock())
    teacher.answer(0, 1)
    directory = tmp_path / "ann"
    with open(directory / "labels.bin", "ab") as file:
        file.write(b"LBL1 half a record being written")  # what a live writer's next append looks like mid-way
    with open(directory / "human_events.bin", "ab") as file:
        file.write(b"HEV1 torn")
    before = {path.name: path.read_bytes() for path in directory.iterdir() if path.is_file()}
    dataset = PreferenceDataset.open(directory, read_only=True)
    log = FeedbackLog(directory, read_only=True)
    assert len(dataset) == 1 and [e["event"] for e in log.events()] == ["label"] and len(log.queries()) == 2
    assert {path.name: path.read_bytes() for path in directory.iterdir() if path.is_file()} == before
    with pytest.raises(ValueError, match="read-only"):
        dataset.append(segments(1, 0.0), segments(1, 0.1), np.array([1.0]), 3)
    with pytest.raises(ValueError, match="read-only"):
        log.add_event({"event": "skip"})
    FeedbackLog(tmp_path / "missing", read_only=True)
    assert not (tmp_path / "missing").exists()


def test_the_page_address_is_kept_in_the_run_folder_owner_only_and_reused(tmp_path):
    from sb3_lemur.config import load_zoo_config
    from sb3_lemur.human.labelling import ADDRESS_FILE, serve_labelling

    config = load_zoo_config("lemur", "mo-two-goal-point-v0", overrides=["teachers:human"])
    first = HumanTeacher("human", [0.5, 0.5])
    server = serve_labelling([first], "mo-two-goal-point-v0", config, quiet=True, run_dir=tmp_path)
    url = server.url(first)
    server.stop()
    assert (tmp_path / ADDRESS_FILE).stat().st_mode & 0o777 == 0o600
    resumed = HumanTeacher("human", [0.5, 0.5])  # a resumed run's teacher: a fresh token, until the file's is reused
    server = serve_labelling([resumed], "mo-two-goal-point-v0", config, quiet=True, run_dir=tmp_path)
    try:
        assert server.url(resumed) == url
    finally:
        server.stop()


def offscreen_gl(monkeypatch) -> None:
    if not os.environ.get("MUJOCO_GL"):
        if ctypes.util.find_library("OSMesa") is None:
            pytest.skip("needs off-screen GL: MUJOCO_GL=egl, or Debian's libosmesa6")
        monkeypatch.setenv("MUJOCO_GL", "osmesa")


def cheetah_running_at_5_m_s() -> np.ndarray:
    """Six MO-HalfCheetah observations whose root x velocity is 5 m/s forward, whatever the legs do."""
    live = make_mo_env("mo-halfcheetah-v5")
    observation, _ = live.reset(seed=1)
    observations = []
    for _ in range(6):
        observation, *_ = live.step(np.ones(6, np.float32))
        observations.append(observation)
    live.close()
    observations = np.array(observations)
    observations[:, 8] = 5.0  # the root's x velocity
    return observations


def test_a_cheetah_clip_follows_the_body_as_it_runs_over_the_floor(monkeypatch):
    from sb3_lemur.human.clips import use_tracking_camera

    offscreen_gl(monkeypatch)
    observations = cheetah_running_at_5_m_s()
    env = make_mo_env("mo-halfcheetah-v5", render_mode="rgb_array", width=64, height=64)
    env.reset(seed=0)
    assert use_tracking_camera(env)
    frames = ClipRenderer(lambda: env, frame_size=64).render_segment(env, observations, None)
    assert env.unwrapped.data.qpos[0] == pytest.approx(6 * 5.0 * env.unwrapped.dt)  # the body moved forward
    assert not np.array_equal(frames[0], frames[-1])
    # The camera tracks the body: it stays in the picture (its colour, brown, is in the last frame as in the first).
    brown = [(f[..., 0].astype(int) - f[..., 2] > 40).sum() for f in (frames[0], frames[-1])]
    assert min(brown) > 0.5 * max(brown) > 0
    env.close()


def test_cheetah_frames_are_drawn_at_clip_size_without_shadows_and_still_show_the_body_on_the_floor(monkeypatch):
    offscreen_gl(monkeypatch)
    renderer = ClipRenderer(lambda: make_mo_env("mo-halfcheetah-v5", render_mode="rgb_array"), frame_size=64)
    env = renderer.new_env()
    model = env.unwrapped.model
    assert not model.light_castshadow.any() and not model.mat_reflectance.any()  # the costly passes are off
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (64, 64, 3)  # drawn at the clip's size, not the env's 480 x 480
    brown = (frame[..., 0].astype(int) - frame[..., 2] > 40).sum()
    floor = frame[40:]  # the checkered floor below the body: light and dark squares
    assert brown > 20 and (floor.mean(-1) > 150).sum() > 50 and (floor.mean(-1) < 60).sum() > 50
    env.close()
    shaded = ClipRenderer(renderer.make_env, frame_size=64, shadows=True, reflections=True).new_env()
    assert shaded.unwrapped.model.light_castshadow.any() and shaded.unwrapped.model.mat_reflectance.any()
    shaded.close()


def test_a_frame_stride_draws_every_kth_step_and_the_body_still_moves_by_every_step(monkeypatch):
    offscreen_gl(monkeypatch)
    observations = cheetah_running_at_5_m_s()
    make = lambda: make_mo_env("mo-halfcheetah-v5", render_mode="rgb_array")  # noqa: E731
    renderer = ClipRenderer(make, fps=15, frame_size=64, frame_stride=2)
    env = renderer.new_env()
    env.reset(seed=0)
    frames = renderer.render_segment(env, observations, None)
    assert len(frames) == 3 and renderer.clip_fps == 7.5  # steps 1, 3, 5, played so that the clip lasts 6 steps
    assert env.unwrapped.data.qpos[0] == pytest.approx(6 * 5.0 * env.unwrapped.dt)
    env.close()
    with pytest.raises(ValueError, match="frame_stride"):
        ClipRenderer(lambda: None, frame_stride=0)


def test_cheetah_frames_carry_the_distance_and_speed_in_a_corner(monkeypatch):
    offscreen_gl(monkeypatch)
    live = make_mo_env("mo-halfcheetah-v5")
    observation, _ = live.reset(seed=1)
    observations = np.array([live.step(np.ones(6, np.float32))[0] for _ in range(3)])
    make = lambda: make_mo_env("mo-halfcheetah-v5", render_mode="rgb_array")  # noqa: E731
    drawn = {}
    for overlay in (True, False):
        for speed in (5.0, 1.0):
            renderer = ClipRenderer(make, frame_size=128, overlay=overlay)
            env = renderer.new_env()
            env.reset(seed=0)
            fast = observations.copy()
            fast[:, 8] = speed
            drawn[overlay, speed] = renderer.render_segment(env, fast, None)[-1].astype(int)
            env.close()
    with_text, plain = drawn[True, 5.0], drawn[False, 5.0]
    changed = np.argwhere(np.abs(with_text - plain).sum(-1) > 0)
    assert len(changed) > 50 and changed[:, 0].max() < 20 and changed[:, 1].min() < 10  # the top-left corner only
    # The text reads the motion: another speed (and so another distance), other digits in the corner.
    assert np.abs(drawn[True, 1.0][:20] - with_text[:20]).sum() > 0
    assert ClipRenderer(make, overlay=True).__getstate__()["overlay"] is True  # the renderer process draws it too


def test_only_the_next_queries_are_drawn_ahead_and_a_renderer_process_draws_them(tmp_path):
    from sb3_lemur.human.clips import EnvMaker

    clock = Clock()
    teacher = make_teacher(tmp_path, "ann", 5, clock)
    renderer = ClipRenderer(EnvMaker("mo-two-goal-point-v0"), fps=10, frame_size=64, render_ahead=2, in_process=False)
    client = create_app([teacher], renderer).test_client()
    renderer.watch(teacher)
    renderer.start()
    try:
        assert renderer._process.pid != os.getpid()  # drawn outside the training process
        deadline = time.monotonic() + 90
        while not all(renderer._drawn(teacher, q) for q in (0, 1)):
            assert time.monotonic() < deadline, "the renderer process drew nothing"
            time.sleep(0.1)
        time.sleep(0.5)
        assert [renderer._drawn(teacher, q) for q in range(5)] == [True, True, False, False, False]  # bounded
        teacher.answer(0, 1)  # the labeller moves on: the next query is drawn
        assert rendered(client, teacher, 2, timeout=60) == "ready"
        assert client.get(f"/api/queries/4?token={teacher.token}").get_json()["clips"] in ("queued", "rendering")
        assert rendered(client, teacher, 4, timeout=60) == "ready"  # asked for out of turn: drawn next
    finally:
        renderer.stop()
    assert renderer._process is None


def http_call(port: int, method: str, path: str, token: str, tab: str, body: dict | None = None) -> tuple[int, dict]:
    """One request of a tab to the labelling server: its status and JSON reply ({} for a clip)."""
    import json
    import urllib.error
    import urllib.request

    url = f"http://127.0.0.1:{port}{path}{'&' if '?' in path else '?'}token={token}&tab={tab}"
    data = None if body is None else json.dumps(body).encode()
    request = urllib.request.Request(url, data=data, method=method, headers={"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            payload = response.read()
            is_json = response.headers.get_content_type() == "application/json"
            return response.status, json.loads(payload) if is_json else {}
    except urllib.error.HTTPError as error:
        return error.code, json.loads(error.read() or b"{}")


def labelling_tab(
    port: int, teacher: HumanTeacher, tab: str, acknowledged: dict[str, list[int]], failures: list[str],
    keep_waiting: Callable[[], bool] = lambda: False, on_answer: Callable[[], None] = lambda: None,
) -> None:  # fmt: skip
    """A tab answering its teacher's queries as the page does (clips fetched, shown, then the answer) until none is
    left and ``keep_waiting()`` is false; acknowledged query ids and anything unexpected are recorded."""
    try:
        while True:
            status, reply = http_call(port, "GET", "/api/next", teacher.token, tab)
            query = reply["query"]
            if query is None:
                if not keep_waiting():
                    return
                time.sleep(0.5)  # an idle page asks again every 2 s; no faster, so that training is not starved
                continue
            deadline = time.monotonic() + 60
            while (clips := http_call(port, "GET", f"/api/queries/{query['id']}", teacher.token, tab)[1]["clips"]) != "ready":
                if clips == "failed" or time.monotonic() > deadline:
                    failures.append(f"{teacher.name} {tab} {query['id']}: clips {clips}")
                    return
                time.sleep(0.02)
            for side in "01":
                assert http_call(port, "GET", f"/api/clips/{query['id']}/{side}", teacher.token, tab)[0] == 200
            assert http_call(port, "POST", "/api/shown", teacher.token, tab, {"query_id": query["id"]})[0] == 200
            time.sleep(0.06)
            status, reply = http_call(port, "POST", "/api/answer", teacher.token, tab, {"query_id": query["id"], "label": 1})
            if status == 200:
                acknowledged[teacher.name].append(query["id"])
                on_answer()
            else:
                failures.append(f"{teacher.name} {tab} {query['id']}: {status} {reply}")
    except Exception as error:  # noqa: BLE001 - reported by the test's assertion
        failures.append(repr(error))


def test_several_labellers_answering_at_once_lose_and_duplicate_nothing(tmp_path):
    import threading

    from sb3_lemur.human.server import LabellingServer

    clock = time.monotonic
    teachers = []
    for i, name in enumerate(("ann", "bob")):
        teacher = HumanTeacher(name, [0.5, 0.5], min_view_s=0.05, clock=clock)
        teacher.attach(PreferenceDataset.open_or_create(tmp_path / name, name, 2, 2, H))
        teacher.enqueue(segments(5, 0.1 * i), segments(5, 0.1 * i + 0.05), step=7)
        teachers.append(teacher)
    renderer = ClipRenderer(lambda: make_mo_env("mo-two-goal-point-v0", render_mode="rgb_array"), fps=10, frame_size=32)
    server = LabellingServer(teachers, renderer).start()
    acknowledged: dict[str, list[int]] = {"ann": [], "bob": []}
    failures: list[str] = []

    def labeller(teacher: HumanTeacher, tab: str) -> None:
        labelling_tab(server.port, teacher, tab, acknowledged, failures)

    threads = [threading.Thread(target=labeller, args=(t, f"tab{k}")) for t in teachers for k in range(3)]
    try:
        for thread in threads:
            thread.start()
        for thread in threads:
            thread.join(120)
    finally:
        server.stop()
    assert not failures, failures
    for teacher in teachers:
        stored = PreferenceDataset.open(tmp_path / teacher.name, read_only=True).query_ids.tolist()
        assert sorted(stored) == sorted(acknowledged[teacher.name]) == list(range(5))  # none lost, none twice
        events = FeedbackLog(tmp_path / teacher.name, read_only=True).events()
        assert sorted(e["query_id"] for e in events) == list(range(5))


@pytest.mark.slow  # about 40 s: a LEMUR run of 600 MORL steps with two people, three tabs each
def test_several_labellers_answer_while_a_training_run_goes_on_and_nothing_is_lost_or_duplicated(tmp_path, one_torch_thread):
    import threading

    from sb3_lemur.config import load_zoo_config
    from sb3_lemur.lemur import LEMUR

    config = load_zoo_config("lemur", "mo-two-goal-point-v0", overrides=[
        "teachers:[{name: ann, kind: human}, {name: bob, kind: human}]", "n_timesteps:600", "explorer_steps:200",
        "explorer.learning_starts:100", "queries_per_session:4", "total_queries:8", "feedback_interval:200",
        "population.exchange_every:200", "population.pop_size:2", "checkpoint_freq:0", "reward_model.epochs_first:3",
        "reward_model.epochs_update:2", "member.batch_size:32", "eval_episodes:1", "human.render_process:false",
        "human.min_view_s:0.05", "human.refit_labels:3", "human.frame_size:32",
    ])  # fmt: skip
    lemur = LEMUR("mo-two-goal-point-v0", config, tmp_path / "run", verbose=0)
    lemur.start_labelling(quiet=True)
    port = lemur.labelling.port
    errors: list[BaseException] = []

    def train() -> None:
        try:
            lemur.learn()
        except BaseException as error:  # noqa: BLE001 - reported below
            errors.append(error)

    training = threading.Thread(target=train, name="training")
    acknowledged: dict[str, list[int]] = {"ann": [], "bob": []}
    failures: list[str] = []
    steps_at_answers: list[int] = []
    humans = [lemur.teacher(name) for name in ("ann", "bob")]

    deadline = time.monotonic() + 120

    def keep_waiting() -> bool:  # more queries come with the next sessions, until the budget is answered
        return sum(map(len, acknowledged.values())) < 16 and time.monotonic() < deadline

    tabs = [
        threading.Thread(target=labelling_tab, args=(port, teacher, f"tab{k}", acknowledged, failures, keep_waiting,
                                                     lambda: steps_at_answers.append(lemur.num_timesteps)))
        for teacher in humans for k in range(3)
    ]  # fmt: skip
    try:
        training.start()
        for tab in tabs:
            tab.start()
        for tab in tabs:
            tab.join(120)
        training.join(120)
    finally:
        lemur.close()
    assert not errors and not training.is_alive(), errors
    assert not failures, failures
    assert lemur.num_timesteps == 600  # training went on to its budget
    # Answers arrived while the members trained: the env steps advanced between the first answer and the last, and
    # the last one came before the run's end.
    assert len(steps_at_answers) == 16 and steps_at_answers[0] < steps_at_answers[-1] < 600
    for teacher in humans:
        stored = lemur.learner.datasets[teacher.name].query_ids.tolist()
        assert sorted(stored) == sorted(acknowledged[teacher.name]) == list(range(8))  # none lost, none twice
        on_disk = PreferenceDataset.open(tmp_path / "run" / "preferences" / teacher.name, read_only=True)
        assert sorted(on_disk.query_ids.tolist()) == list(range(8))
        events = FeedbackLog(tmp_path / "run" / "preferences" / teacher.name, read_only=True).events()
        assert sorted(e["query_id"] for e in events) == list(range(8))
    assert lemur.queries_used() == {"ann": 8, "bob": 8}
