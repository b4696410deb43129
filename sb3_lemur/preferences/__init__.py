"""Preference feedback: trajectory segments, the teachers who compare them, and the datasets that keep their answers."""

from sb3_lemur.preferences.datasets import (
    CorruptDatasetError,
    CorruptRecordsWarning,
    CorruptTailWarning,
    PreferenceDataset,
)
from sb3_lemur.preferences.segments import SegmentBatch, gather_segments, sample_segments, valid_segment_starts
from sb3_lemur.preferences.teachers import PRESETS, ScriptedTeacher, Teacher, TeacherPanel, WeightSchedule

__all__ = [
    "PRESETS",
    "CorruptDatasetError",
    "CorruptRecordsWarning",
    "CorruptTailWarning",
    "PreferenceDataset",
    "ScriptedTeacher",
    "SegmentBatch",
    "Teacher",
    "TeacherPanel",
    "WeightSchedule",
    "gather_segments",
    "sample_segments",
    "valid_segment_starts",
]
