"""catbench's one error type.

`CatbenchError` is what catbench refuses: a bad argument, file, field, configuration or weight file. Every command
prints one as a single line naming the file and field and exits non-zero (`catbench.cli`), never a traceback.
`catbench.scenario.types.ScenarioError` is its subclass for a scene's own problems (a bank, a scene file, its
arrays). It is a `ValueError`, so callers that expect one from a bad value still catch it.
"""


class CatbenchError(ValueError):
    """Input or configuration that catbench refuses, with a message that names the file and field."""
