"""Test-session set-up shared by every test package."""

import os

# Headless offscreen rendering; must be set before the first `import mujoco` of the
# session picks its OpenGL backend.
os.environ.setdefault("MUJOCO_GL", "egl")
