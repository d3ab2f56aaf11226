"""A confounded structural causal model, learned as a JPT: truth, observational and interventional answers
side by side, then the certificate, the cause ranking, a failure diagnosis, a corrected next attempt, and the
primary cause named among the causes a tester implicates (``suspects``).

    z ~ N(0, 1)                  (confounder, also a plan parameter)
    x = 0.6 z + N(0, 0.8^2)      (cause)
    y = x + z + N(0, 0.5^2)      (effect; success iff y >= 0)

Run: ``PYTHONPATH=. python examples/confounded_scm.py``.
"""

from __future__ import annotations

import math

import numpy as np
import pandas as pd
import torch
from scipy.stats import norm

from torch_causal_pc.causal import CausalCircuit, CausalSamplingCorrection
from torch_causal_pc.learning import fit_jpt

SUCCESS = {"y": (0.0, math.inf)}


def main() -> None:
    rng = np.random.default_rng(0)
    n = 5000
    z = rng.normal(0, 1, n)
    x = 0.6 * z + rng.normal(0, 0.8, n)
    y = x + z + rng.normal(0, 0.5, n)
    circuit = fit_jpt(
        pd.DataFrame({"x": x, "z": z, "y": y}),
        features=["x", "z"],
        targets=["y"],
        min_samples_leaf=40,
        precision=0.1,
    )
    cc = CausalCircuit(circuit, ["x", "z"], "y", effect_event=SUCCESS)
    print(f"JPT: {circuit.table.num_components} leaves\n")

    xs = np.linspace(-1.5, 1.5, 7)
    truth = norm.cdf(xs / math.sqrt(1.25))  # y | do(x) ~ N(x, 1 + 0.25)
    observational = norm.cdf(1.6 * xs / math.sqrt(0.89))  # y | x ~ N(1.6 x, 0.64 + 0.25)
    learned_obs = cc.interventional_probability(SUCCESS, do={"x": xs}, adjustment=[]).numpy()
    learned_do = cc.interventional_probability(SUCCESS, do={"x": xs}).numpy()
    print(
        f"{'x':>6} {'truth do(x)':>12} {'P(y>=0|x)':>10} {'JPT P(.|x)':>11} {'JPT do(x)':>10} "
        f"{'positivity':>11}"
    )
    for row in zip(
        xs, truth, observational, learned_obs, learned_do, cc.positivity("x", xs).numpy(), strict=False
    ):
        print(f"{row[0]:6.2f} {row[1]:12.3f} {row[2]:10.3f} {row[3]:11.3f} {row[4]:10.3f} {row[5]:11.3f}")
    print(
        f"mean |error|: interventional {np.abs(learned_do - truth).mean():.3f}, "
        f"observational {np.abs(observational - truth).mean():.3f}\n"
    )

    print(cc.verify(), "\n")
    print("ranking (ATE_norm):", [(v.name, round(s, 3)) for v, s in cc.rank_causes()])
    print("md-vtree:\n" + str(cc.mdvtree), "\n")

    diagnosis = cc.diagnose({"x": -1.2, "z": -0.8})
    print(diagnosis, "\n")
    correction = CausalSamplingCorrection(diagnosis, cc)
    rows = correction.sample(5, torch.Generator().manual_seed(0))
    print(
        f"next attempts ({[v.name for v in correction.variables]}), {correction.cause.name} drawn from "
        f"[{correction.window[0]:.3f}, {correction.window[1]:.3f}):"
    )
    print(rows.numpy().round(3))
    success = cc.diagnose(rows).plan_probability  # full rows are accepted as plans
    print("P(success | corrected plan):", success.numpy().round(3))

    # a tester whose check of x passed implicates z alone: the primary cause is then named among the suspects
    among = cc.diagnose({"x": -1.2, "z": -0.8}, suspects=["z"])
    print(f"\nnamed among {among.suspect_names()}: {among.primary_cause.name}, recommended region "
          f"{among.recommended_region}, P(success | do(rec)) = {among.recommended_probability:.3f}")


if __name__ == "__main__":
    main()
