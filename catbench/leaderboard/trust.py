"""What ties an entry to things outside its own file: the policy files and weights it names, and the commit its
verification record names.

A board entry must be re-runnable from the repository, so every path an entry names is relative to the repository
root, resolves inside it (no `..` or absolute path out of it) and exists with the sha256 the entry gives — except a
seed's policy file given as `path: null`, which says the file is not shipped (`verify` skips that seed and says
so). A registered agent's entry pins the weight files the agent loads by default. A `verified` record must hold the
digest of the entry's current content (`catbench.leaderboard.digest`), pin the same weights, stay inside the
entry's seeds and scenes, and name a commit this repository has.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

from catbench.errors import CatbenchError
from catbench.io import file_sha256
from catbench.leaderboard.common import Problem
from catbench.leaderboard.digest import Submission, pinned_weights, record_digest
from catbench.leaderboard.schema import POLICY_FILES, PolicySubmission

REPO = Path(__file__).resolve().parents[2]
"""The repository root: entry paths are relative to it."""


def repo_path(text: str, where: str) -> Path:
    """The file an entry's relative `text` names, refused (naming `where`) when it is absolute or leaves the
    repository."""
    path = Path(text)
    resolved = (REPO / path).resolve()
    if path.is_absolute() or not resolved.is_relative_to(REPO):
        raise CatbenchError(f"{where}: {text!r} is not a path inside the repository (give it relative to its root)")
    return resolved


def _file_problem(text: str, sha256: str | None, where: str) -> Problem | None:
    try:
        path = repo_path(text, where)
    except CatbenchError as err:
        return Problem(where, str(err).partition(": ")[2])
    if not path.is_file():
        return Problem(where, f"{text!r} does not exist in the repository")
    if sha256 is not None and file_sha256(path) != sha256:
        return Problem(where, f"{text!r} has sha256 {file_sha256(path)[:12]}…, the entry says {sha256[:12]}…")
    return None


def agent_weights(name: str) -> dict[str, str]:
    """sha256 of the weight files a registered agent loads by default (its registry entry's, or a shipped
    agent's policy file)."""
    from catbench.agents.registry import AGENTS
    from catbench.agents.rl import SHIPPED_ENV_VARS, shipped_path

    files = dict(AGENTS[name].weight_files())
    if name in SHIPPED_ENV_VARS:
        files.setdefault(name, shipped_path(name))
    return {key: file_sha256(path) for key, path in sorted(files.items())}


def _policy_problems(sub: PolicySubmission) -> list[Problem]:
    from catbench.agents.registry import agent_names

    params = sub.method.parameters
    agent, files = params.get("agent"), params.get("policy_files")
    if agent is not None:
        if agent not in agent_names():
            return [Problem("$.method.parameters.agent", f"{agent!r} is not a registered agent "
                            f"({', '.join(agent_names())}); a policy file goes in policy_files")]  # fmt: skip
        return []
    if not isinstance(files, dict):
        return [Problem("$.method.parameters", "needs 'agent' (a registered agent) or 'policy_files'")]
    try:
        entries = POLICY_FILES.validate_python(files)
    except ValueError as err:
        return [Problem("$.method.parameters.policy_files", f"not {{seed: {{path, sha256}}}} ({err})")]
    problems = [Problem("$.method.parameters.policy_files", f"no entry for seed {s}")
                for s in sub.seeds if str(s) not in entries]  # fmt: skip
    for seed, entry in entries.items():
        where = f"$.method.parameters.policy_files.{seed}.path"
        problem = None if entry.path is None else _file_problem(entry.path, entry.sha256, where)
        problems += [problem] if problem else []
    return problems


def path_problems(sub: Submission) -> list[Problem]:
    """Every named file that is outside the repository, missing, or not the sha256 the entry gives."""
    problems = []
    if sub.artifacts.path is not None:
        problem = _file_problem(sub.artifacts.path, sub.artifacts.sha256, "$.artifacts.path")
        problems += [problem] if problem else []
    return problems + (_policy_problems(sub) if isinstance(sub, PolicySubmission) else [])


def is_commit(sha: str) -> bool | None:
    """Whether this repository has commit `sha` (None: no git checkout to ask, or a shallow clone, which lacks the
    history a verification names)."""
    try:
        shallow = subprocess.run(["git", "-C", str(REPO), "rev-parse", "--is-shallow-repository"],
                                 capture_output=True, check=True, timeout=5, text=True)  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    if shallow.stdout.strip() == "true":
        return None
    found = subprocess.run(["git", "-C", str(REPO), "cat-file", "-e", f"{sha}^{{commit}}"],
                           capture_output=True, timeout=5)  # fmt: skip
    return found.returncode == 0


def verification_problems(sub: Submission) -> list[Problem]:
    """A `verified` status needs a record that matches the entry as it is now (see the module docstring)."""
    v = sub.verification
    if (sub.status == "verified") != (v is not None):
        need = "a record" if sub.status == "verified" else "null"
        return [Problem("$.verification", f"status {sub.status!r} needs verification to be {need}")]
    if v is None:
        return []
    problems = []
    if v.digest != record_digest(sub):
        problems.append(Problem("$.verification.digest", "does not match the entry's content (changed after it was "
                                "verified?); re-run `leaderboard verify --write`"))  # fmt: skip
    if dict(v.weights_sha256) != pinned_weights(sub):
        problems.append(Problem("$.verification.weights_sha256", "is not the weights the entry pins"))
    if not set(v.seeds) <= set(sub.seeds) or v.scenes > sub.benchmark.n_scenarios or v.n_identical > v.n_episodes:
        problems.append(Problem("$.verification", f"re-ran seeds {v.seeds} on {v.scenes} scenes with "
                                f"{v.n_identical} of {v.n_episodes} identical: not within the entry"))  # fmt: skip
    if is_commit(v.git_sha) is False:
        problems.append(Problem("$.verification.git_sha", f"{v.git_sha} is not a commit of this repository"))
    return problems
