"""What a verification record vouches for, as one sha256 (`Verification.digest`).

The record is only worth something if it cannot be moved to other content: its digest covers the entry's canonical
content — `benchmark`, `seeds`, `method.parameters` (what re-runs it), `metrics`, `episodes`, `artifacts` — as
sorted-key compact JSON, plus the record's own scope: the commit it was re-run on (`git_sha`, `dirty`), the weight
files it loaded (`weights_sha256`), and the scenes and seeds it re-ran. Editing an episode, figure, option or weight
after verification changes the digest, and `validate` refuses the stale record. Fields the schema gained later
(a generator's realism and fault) are in the content where an entry has them and absent where it does not
(`schema._Additions`), so an older entry keeps its digest. It is a checksum, not a signature: what
stops a forged record is `validate` asking that its commit exist in the repository and CI re-running every entry
whose file changed since the commit it was verified on (`tests/leaderboard/test_reverify.py`).
"""

from __future__ import annotations

import hashlib
import json
from typing import Any

from catbench.leaderboard.schema import POLICY_FILES, GeneratorSubmission, PolicySubmission

Submission = GeneratorSubmission | PolicySubmission
SCOPE = ("git_sha", "dirty", "weights_sha256", "scenes", "seeds")
"""The verification record's fields the digest covers besides the content."""


def canonical_content(sub: Submission) -> str:
    """The part of an entry a verification vouches for, as canonical JSON (the environment, creation time and
    description are the submitter's notes, not results)."""
    data = sub.model_dump(mode="json", by_alias=True)
    content = {key: data[key] for key in ("benchmark", "seeds", "metrics", "episodes", "artifacts")}
    content["parameters"] = data["method"]["parameters"]
    return json.dumps(content, sort_keys=True, separators=(",", ":"), allow_nan=False)


def digest(sub: Submission, scope: dict[str, Any]) -> str:
    """sha256 of the canonical content and a re-run's `scope` (`SCOPE` of a verification record)."""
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
