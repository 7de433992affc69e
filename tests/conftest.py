"""Shared fixtures. Headless rendering on CPU goes through Mesa's EGL unless told otherwise."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
