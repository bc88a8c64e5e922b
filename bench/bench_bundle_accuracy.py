"""Accuracy of model bundles on FACT sessions they were not trained on (argmax per window).

    .venv/bin/python bench/bench_bundle_accuracy.py DATA BUNDLE_DIR...

Windows are built as a test fold's (`PolicyData.arrays(..., training=False)`: timing sets
balanced, OTP as it is) with each bundle's own feature rule (and, for a bundle with a context
rule, the context vectors as `train --context` builds them: policy.temporal.context_arrays); prints
one `BENCH` line per bundle and classifier.
"""

from __future__ import annotations

import argparse

import numpy as np

from policy.bundle import load_bundle
from policy.dataset import PolicyData
from policy.ensemble import model_probabilities
from policy.features import FeatureRecipe
from policy.labels import CLASSIFIERS
from policy.temporal import context_arrays


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("data", help="FACT files or a folder of them")
    parser.add_argument("bundles", nargs="+")
    args = parser.parse_args()
    data = PolicyData.load([args.data], progress=False)
    for path in args.bundles:
        bundle = load_bundle(path)
        recipe = FeatureRecipe(
            bundle.feature_rule,
            augment=False,
            otp_oversampling="none",
            model=bundle.model_kind,
            context=bundle.context_rule,
        )
        print(f"# bundle {bundle.version} (feature rule {bundle.feature_rule}) on {len(data.names)} sessions")
        for i, c in enumerate(CLASSIFIERS):
            rng, context = np.random.default_rng([0, i]), None
            if recipe.context:
                x, context, y = context_arrays(data.poses, c, data.samples[c], rng, False, recipe)
            else:
                x, y = data.arrays(c, data.samples[c], rng, training=False, recipe=recipe)
            predicted = model_probabilities(bundle.numpy_models[c], x, context).argmax(axis=1)
            print(f"BENCH accuracy_{bundle.version}_{c} {100 * np.mean(predicted == y):.1f} %")


if __name__ == "__main__":
    main()
