"""Two builds or options on the same inputs and seeds: per-input paired figures and the keep rule.

A change to the filter's defaults or kernels is kept only if, over a suite of inputs, divergences
do not increase significantly and no input's paired mean ATE gets significantly worse
(``keep_rule``). Each input contributes the trials both sides ran with the same seeds.
"""

from __future__ import annotations

from dataclasses import dataclass

from slam_ann.eval.stats import bootstrap_mean_ci, holm, mcnemar_p, sign_flip_p

# Family-wise significance level of the keep rule.
ALPHA = 0.05


@dataclass(frozen=True)
class Outcome:
    """One trial's outcome: its seed, ATE RMSE (m) and whether it diverged."""

    seed: int
    ate_m: float
    diverged: bool


def paired_input(a: list[Outcome], b: list[Outcome]) -> dict:
    """B against A on one input, over the seeds both ran: the mean ATE difference (B - A) with a
    bootstrap interval and the exact sign-flip p-value; diverged counts and McNemar's exact p."""
    by_seed = {t.seed: t for t in b}
    pairs = [(t, by_seed[t.seed]) for t in a if t.seed in by_seed]
    d = [y.ate_m - x.ate_m for x, y in pairs]
    only_a = sum(x.diverged and not y.diverged for x, y in pairs)
    only_b = sum(y.diverged and not x.diverged for x, y in pairs)
    return {
        "pairs": len(pairs),
        "ate_diff_mean_m": bootstrap_mean_ci(d).to_json(),
        "ate_diff_p": sign_flip_p(d),
        "diverged_a": sum(x.diverged for x, _ in pairs),
        "diverged_b": sum(y.diverged for _, y in pairs),
        "diverged_only_a": only_a,
        "diverged_only_b": only_b,
        "divergence_p": mcnemar_p(only_a, only_b),
    }


def keep_rule(per_input: dict[str, dict], alpha: float = ALPHA) -> dict:
    """The verdict on B from ``paired_input`` results by input name. B is kept unless its
    divergences increase significantly (McNemar's exact test on all pairs of the suite, one-sided
    at ``alpha``) or an input's mean ATE gets significantly worse (sign-flip tests, Holm over the
    inputs at ``alpha``). B is better when kept and divergences fall significantly or some input
    is significantly better. Marks each input's ``ate_diff_significant``."""
    names = list(per_input)
    only_a = sum(per_input[n]["diverged_only_a"] for n in names)
    only_b = sum(per_input[n]["diverged_only_b"] for n in names)
    p_two = mcnemar_p(only_a, only_b)
    more_div = only_b > only_a and p_two / 2 < alpha
    fewer_div = only_a > only_b and p_two / 2 < alpha
    signif = holm([per_input[n]["ate_diff_p"] for n in names], alpha)
    worse, better = [], []
    for n, s in zip(names, signif, strict=True):
        per_input[n]["ate_diff_significant"] = bool(s)
        if s:
            (worse if per_input[n]["ate_diff_mean_m"]["estimate"] > 0 else better).append(n)
    keep = not more_div and not worse
    return {
        "alpha": alpha,
        "diverged_only_a": only_a,
        "diverged_only_b": only_b,
        "divergence_p": p_two,
        "divergences_increase": more_div,
        "divergences_decrease": fewer_div,
        "inputs_worse": worse,
        "inputs_better": better,
        "keep_b": keep,
        "b_better": keep and (fewer_div or bool(better)),
    }
