"""What the labelling page tells a person about an env: the task, a legend of the picture, the objectives.

A person answers at their own preferences (their anchor), so the page does not show the weight a query was asked at
(see docs/labelling.md): it asks which clip the person prefers, and names the objectives they may weigh. The text of
an env comes from the run's ``human`` section (``task``, ``legend``) when set, else from :data:`TASKS`, else a generic
one built from the env's id.
"""

from __future__ import annotations

from typing import Any

GENERIC = {
    "description": "Two short clips of the agent. Pick the one you prefer, by your own judgement of the objectives.",
    "legend": "",
    "objectives": [],
}

TASKS: dict[str, dict[str, Any]] = {
    "mo-two-goal-point-v0": {
        "description": "A black square moves in an arena towards two goals. Pick the clip whose square does better by your "
        "own trade-off between reaching the red goal and reaching the blue goal.",
        "legend": "Black square: the agent. Red square: goal A (upper left). Blue square: goal B (upper right). "
        "Grey card: the episode was over.",
        "objectives": ["A: be close to the red goal", "B: be close to the blue goal"],
    },
    "mo-halfcheetah-v5": {
        "description": "A two-legged cheetah runs along the floor. Pick the clip whose cheetah does better by your own "
        "trade-off between running forward fast and using little energy.",
        "legend": "The camera follows the cheetah: watch the floor's tiles pass to judge its speed; forward is to the "
        "right. Top left: the distance run since the clip began and the current forward speed. Grey card: the episode "
        "was over.",
        "objectives": ["forward speed (to the right)", "energy: small, smooth joint torques"],
    },
    "mo-hopper-v5": {
        "description": "A one-legged hopper moves along the floor. Pick the clip whose hopper does better by your own "
        "trade-off between moving forward and jumping high.",
        "legend": "The camera follows the hopper: watch the floor to judge its speed; forward is to the right. "
        "Top left: the distance moved since the clip began and the current forward speed. Grey card: the episode was "
        "over.",
        "objectives": ["forward speed (to the right)", "jump height"],
    },
}
TASKS["mo-two-goal-point-discrete-v0"] = TASKS["mo-two-goal-point-v0"]


def task_for(env_id: str, settings: Any = None) -> dict[str, Any]:
    """The page's task text for an env.

    :param env_id: the env
    :param settings: the run's ``human`` section (its ``task`` and ``legend`` replace the shipped text when set)
    """
    task = {"title": env_id, **GENERIC, **TASKS.get(env_id, {})}
    if settings is not None:
        if getattr(settings, "task", ""):
            task["description"] = settings.task
        if getattr(settings, "legend", ""):
            task["legend"] = settings.legend
    return task


__all__ = ["TASKS", "task_for"]
