"""The action-set families, one registry entry each: how a family's names read and how a task
configuration makes the :data:`~dcob_jax.action_sets.ActionSetSpec` of a name.

* ``dcob``:   'DCOB', the set of eqs. 4–13 with the task's interval factors (``cfg.dcob_intervals``);
* ``radial``: 'R<n>', the n directions of eq. 25 for ``cfg.radial_steps`` steps of ``cfg.radial_u_max``;
* ``grid``:   'GRID<n>' (odd n), the grid of eq. 33 from ``cfg.grid_delta_phi``, ``grid_steps``,
  ``grid_reference`` and ``grid_uncontrolled``.

A task lists the families it allows (:mod:`dcob_jax.tasks`); :func:`action_set_specs` reads a
list of names against them. Adding a family is one :class:`ActionSetFamily` in
:data:`ACTION_SET_FAMILIES` (with :func:`register_action_set_family`)::

    register_action_set_family(ActionSetFamily(
        "coarse_radial", "C", "'C<n>' with 1 <= n <= 8", lambda n: 1 <= n <= 8,
        lambda n, cfg: RadialSet(n, 2 * cfg.radial_steps, cfg.radial_u_max)))
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Sequence

from dcob_jax.action_sets import ActionSetSpec, DCOBSet, GridSet, RadialSet


@dataclasses.dataclass(frozen=True)
class ActionSetFamily:
    """One family of action sets.

    name:   the family's key, as a task lists it ('dcob', 'radial', 'grid')
    prefix: its names start with it ('DCOB', 'R', 'GRID'; upper case)
    form:   its names in words, for the message of an unknown name
    sizes:  None: the name is the prefix alone; else which n of '<prefix><n>' are valid
    build:  (n or None, task config) -> the set's spec
    """

    name: str
    prefix: str
    form: str
    sizes: Callable[[int], bool] | None
    build: Callable[[int | None, Any], ActionSetSpec]

    def matches(self, name: str) -> bool:
        """Whether an (upper-case) name is one of this family's."""
        if self.sizes is None:
            return name == self.prefix
        digits = name[len(self.prefix):]
        return (name.startswith(self.prefix) and digits.isascii() and digits.isdigit()
                and self.sizes(int(digits)))

    def spec(self, name: str, cfg) -> ActionSetSpec:
        """The spec of one of this family's names for a task configuration."""
        return self.build(None if self.sizes is None else int(name[len(self.prefix):]), cfg)


ACTION_SET_FAMILIES: dict[str, ActionSetFamily] = {}


def register_action_set_family(family: ActionSetFamily) -> ActionSetFamily:
    """Add a family to :data:`ACTION_SET_FAMILIES` (its name must be new)."""
    if family.name in ACTION_SET_FAMILIES:
        raise ValueError(f"action_set_family: {family.name!r} is registered already")
    ACTION_SET_FAMILIES[family.name] = family
    return family


register_action_set_family(ActionSetFamily(
    "dcob", "DCOB", "'DCOB'", None, lambda n, cfg: DCOBSet(cfg.dcob_intervals)))
register_action_set_family(ActionSetFamily(
    "radial", "R", "'R<n>' with 1 <= n <= 4096 (e.g. R3, R16)", lambda n: 1 <= n <= 4096,
    lambda n, cfg: RadialSet(n, cfg.radial_steps, cfg.radial_u_max)))
register_action_set_family(ActionSetFamily(
    "grid", "GRID", "'GRID<n>' with odd 3 <= n <= 9 (e.g. GRID3, GRID5)",
    lambda n: n % 2 == 1 and 3 <= n <= 9,
    lambda n, cfg: GridSet(n, cfg.grid_delta_phi, cfg.grid_steps, cfg.grid_reference,
                           cfg.grid_uncontrolled)))


def action_set_families(families: Sequence[str]) -> list[ActionSetFamily]:
    """The registered families of these names (a task's allowed families)."""
    unknown = [f for f in families if f not in ACTION_SET_FAMILIES]
    if unknown:
        raise ValueError(f"action_set_families: unknown family {unknown[0]!r}; registered are "
                         f"{', '.join(map(repr, ACTION_SET_FAMILIES))}")
    return [ACTION_SET_FAMILIES[f] for f in families]


def action_set_specs(names: Sequence[str] | str, cfg, *,
                     families: Sequence[str]) -> list[ActionSetSpec]:
    """The specs of action-set names ('DCOB', 'R16', 'grid5', …; a sequence or comma-separated
    text, case and surrounding blanks ignored) of the allowed ``families``, made from the task
    configuration ``cfg``. Raises a one-line ``ValueError`` starting 'action_sets:' for an empty
    list, a duplicate or a name of no allowed family (naming the allowed forms)."""
    fams = action_set_families(families)
    if isinstance(names, str):
        names = [n for n in names.split(",") if n]
    names = [n.strip().upper() for n in names]
    if not names:
        raise ValueError("action_sets: empty; give at least one action set")
    if len(set(names)) != len(names):
        raise ValueError(f"action_sets: duplicates in {names}")
    specs = []
    for n in names:
        family = next((f for f in fams if f.matches(n)), None)
        if family is None:
            allowed = " or ".join(f.form for f in fams)
            raise ValueError(f"action_sets: unknown action set {n!r}; allowed are {allowed}")
        specs.append(family.spec(n, cfg))
    if len({s.name for s in specs}) != len(specs):  # 'R3' and 'R03'
        raise ValueError(f"action_sets: duplicates in {[s.name for s in specs]}")
    return specs
