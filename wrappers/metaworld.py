"""MOMetaWorld, the paper's MO-MetaWorld env: it lives with the shipped envs (:mod:`sb3_lemur.envs.metaworld`), so
that the package registers it without importing ``wrappers``; this name stays for code that imported it from here."""

from sb3_lemur.envs.metaworld import TASK_REWARD_BOUNDS, MOMetaWorld, make_mo_metaworld

__all__ = ["TASK_REWARD_BOUNDS", "MOMetaWorld", "make_mo_metaworld"]
