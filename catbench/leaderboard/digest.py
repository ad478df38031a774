"""What a verification record vouches for, as one sha256 (`Verification.digest`).

The record is only worth something if it cannot be moved to other content: its digest covers everything a reader
of the entry or the board sees — the whole entry as sorted-key compact JSON (results, `method` with its
description, authors and url, `benchmark`, `seeds`, `artifacts`, `environment`, `code`, `created_utc`) — and the
whole record but the digest itself: the commit it was re-run on (`git_sha`, `dirty`), the weight files it loaded,
the scenes and seeds it re-ran, what it found (`n_episodes`, `n_identical`), where and when (`machine`,
`date_utc`). Editing any of them after verification changes the digest, and `validate` refuses the stale record.
Fields the schema gained later (a generator's realism and fault) are in the content where an entry has them and
absent where it does not (`schema._Additions`), so an older entry keeps its digest. It is a checksum, not a
signature: anyone can recompute it, so what makes "verified" mean anything is the project re-running the entry
(`leaderboard verify`).
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from catbench.leaderboard.schema import POLICY_FILES, GeneratorSubmission, PolicySubmission

Submission = GeneratorSubmission | PolicySubmission
SCOPE = ("date_utc", "machine", "git_sha", "dirty", "weights_sha256", "scenes", "seeds", "n_episodes", "n_identical")
"""The verification record's fields the digest covers besides the content: all but the digest."""


def canonical_content(sub: Submission) -> str:
    """The entry as canonical JSON, less its status and record (the digest covers the record through its scope)."""
    data = sub.model_dump(mode="json", by_alias=True, exclude={"status", "verification"})
    return json.dumps(data, sort_keys=True, separators=(",", ":"), allow_nan=False)


def digest(sub: Submission, scope: dict[str, Any]) -> str:
    """sha256 of the canonical content and a record's `scope` (its `SCOPE` fields)."""
    if set(scope) != set(SCOPE):
        raise ValueError(f"a digest's scope is {', '.join(SCOPE)}, not {', '.join(sorted(scope))}")
    text = canonical_content(sub) + "\n" + json.dumps(scope, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def record_digest(sub: Submission) -> str | None:
    """The digest the entry's verification record should hold (None: no record)."""
    v = sub.verification
    return None if v is None else digest(sub, v.model_dump(mode="json", include=set(SCOPE)))


def pinned_weights(sub: Submission) -> dict[str, Any]:
    """Every weight file the entry names, by name: `artifacts.weights_sha256` and, for a policy of files, each
    seed's file as "policy-s<seed>"."""
    out: dict[str, Any] = dict(sub.artifacts.weights_sha256)
    files = sub.method.parameters.get("policy_files")
    if isinstance(sub, PolicySubmission) and isinstance(files, dict):
        out.update({f"policy-s{seed}": f.sha256 for seed, f in POLICY_FILES.validate_python(files).items()})
    return out
