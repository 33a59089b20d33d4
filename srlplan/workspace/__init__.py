"""Workspaces of Eq. 1-3: H, R, V, A, C, E_V, E_NV, their volumes and ratios.

Public API (docs/architecture.md):

* :func:`workspace_set` (body, placement, modules, method) -> :class:`WorkspaceSet`
  with ``.contains(name, pts_W)``, ``.volumes``, ``.ratios``, ``.rel_error``;
* :func:`eq2_masks` (in_R, in_H, in_V) -> A, C, E_V, E_NV: Eq. 2, written once;
* :func:`analyze` (body, placements, ns, method) -> :class:`AnalysisResult`;
* :class:`Occupancy`, the voxel set.
"""

from srlplan.workspace.analysis import MAX_MODULES, AnalysisResult, analyze, workspace_set
from srlplan.workspace.occupancy import Occupancy
from srlplan.workspace.sets import (
    METHODS,
    SET_NAMES,
    VOLUME_NAMES,
    WorkspaceSet,
    eq2_masks,
    ratios_from_volumes,
)
from srlplan.workspace.volumetric import VolumetricParams

__all__ = ["Occupancy", "WorkspaceSet", "workspace_set", "analyze", "AnalysisResult",
           "VolumetricParams", "eq2_masks", "ratios_from_volumes", "METHODS", "SET_NAMES", "VOLUME_NAMES",
           "MAX_MODULES"]
