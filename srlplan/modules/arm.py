"""The arm as built: a placement and a serial stack of module types.

Paper, Methods "SRL Workspace Calculation": T_arm = prod_{i=1..n} T_i(theta).
Plain data: the module kinds are names; :meth:`ArmModel.specs` resolves them with
:func:`srlplan.modules.resolve.resolve_modules` (the ``srlplan.modules`` plugin
group, so third parties can add module types).
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field

from srlplan.modules.resolve import resolve_modules
from srlplan.modules.types import ModuleSpec


class ArmModel(BaseModel):
    """Placement name and the module kinds from base to tip."""

    model_config = ConfigDict(extra="forbid")

    placement: str = Field(description="Attachment site name on the body, e.g. 'chest'.")
    modules: list[str] = Field(min_length=1, description="Module kinds, base first.")

    @property
    def n(self) -> int:
        return len(self.modules)

    @property
    def n_motors(self) -> int:
        return 3 * len(self.modules)

    def specs(self) -> list[ModuleSpec]:
        """Resolve module kinds to specs (built-in or plugin)."""
        return resolve_modules(self.modules)
