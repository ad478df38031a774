"""The option groups several generators share, written once: how candidates are checked against the ego and
chosen (CAT's self-collision rule: `cat`, `m2i`, `strive`), and how prior candidates are prepared (`cat`, `m2i`).

Generator configs inherit them, so every generator keeps flat keyword options (`check_every=5`) and the same
defaults."""

from __future__ import annotations

from dataclasses import dataclass

from catbench.adversary.collision import SELF_COLLISION_TOLERANCE


@dataclass(frozen=True)
class SelectionOptions:
    """Attributes:
    check_every: frames between overlap checks against the ego; 1 checks every frame (5: the release's 0.5 s).
    self_collision: discard candidates that hit other agents first (and remove blockers if all are discarded).
    allow_removal: when every colliding candidate is discarded, remove the fewest moving blocking vehicles.
    tolerance: metres shaved off each side of both boxes in the self-collision test.
    """

    check_every: int = 1
    self_collision: bool = True
    allow_removal: bool = True
    tolerance: float = SELF_COLLISION_TOLERANCE


@dataclass(frozen=True)
class PriorCandidateOptions(SelectionOptions):
    """`SelectionOptions`, and for candidates drawn from the traffic prior:
    clamp_modes: give modes ranked 7..M the 7th's probability before normalising (the release: on).
    kinematic_tracking: drive each prior candidate with the bounded tracker before scoring (on; off = the release).
    """

    clamp_modes: bool = True
    kinematic_tracking: bool = True


__all__ = ["PriorCandidateOptions", "SelectionOptions"]
