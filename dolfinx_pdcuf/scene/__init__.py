"""Declarative scenes: what the structure is (:mod:`.types`), the model it needs (:mod:`.builder`),
the built-in scenes S1-S3 (:mod:`.builtin`).
"""

from __future__ import annotations

from dolfinx_pdcuf.scene.builder import SceneModel, SceneSolution, build
from dolfinx_pdcuf.scene.types import BeamPart, PDPart, Scene

__all__ = ["BeamPart", "PDPart", "Scene", "SceneModel", "SceneSolution", "build"]
