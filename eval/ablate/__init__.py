"""Scripted ablations that regenerate seed 000's tables (and seed 001's leap study and soft stage, seed 002's comparison, GA vs BO vs random) (`cli ablate NAME`): one file per kind,
one result JSON each (results/ablate_<name>.json), a results page from them (eval.report)."""

from eval.ablate.common import PRESETS, Preset  # noqa: F401


def ablations() -> dict:
    from eval.ablate.codesign import codesign, crural, grid
    from eval.ablate.finetune import finetune
    from eval.ablate.leap import leap
    from eval.ablate.maml import maml
    from eval.ablate.optimizers import optimizers
    from eval.ablate.pretrain_arms import dr, gamma
    from eval.ablate.soft import soft

    return {"dr": dr, "gamma": gamma, "finetune": finetune, "grid": grid, "crural": crural, "codesign": codesign, "maml": maml, "leap": leap, "soft": soft,
            "optimizers": optimizers}
