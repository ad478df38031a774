"""A newcomer's training pipeline in one file: the rule-based attack on every episode (one registration)."""

from __future__ import annotations

from catbench.train.pipelines import Pipeline, PipelineContext, register_pipeline


def every_episode_rule(context: PipelineContext):
    """The rule-based generator against the logged ego path, on every episode."""
    from catbench.adversary import get_generator

    generator = get_generator("rule")
    return lambda scenario, rng: generator.generate(scenario, None, rng).to_traffic(scenario)


register_pipeline(Pipeline("plugin_rule", every_episode_rule, label="Rule every episode (plug-in)",
                           description="rule-based attacks on every episode"))  # fmt: skip
