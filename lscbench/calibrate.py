"""``python -m lscbench.calibrate``: is the sensing requirement free, binding or infeasible? (system-model §9.1)

Over K eval episodes with straight flights it reports the distribution of
- the average sensing SNR that rate-only beams leak onto the target (the fast per-slot engine with λ = 0),
- the largest average SNR any beam can reach (all power on the target, closed form),
- the rate-only sum-rate,
and classifies each episode: ``free`` (rate-only beams already meet Γ_min), ``binding`` (they miss it but the
maximum reaches it) or ``infeasible`` (even the maximum misses it).
"""

from __future__ import annotations

import sys
from collections import Counter

import numpy as np
from tqdm import tqdm

from lscbench.cli import OneLineParser, report_error, scenario_with_overrides
from lscbench.episodes import make_episodes, straight_flight_channels
from lscbench.model.scenario import ConfigError, Scenario
from lscbench.model.units import linear_to_db
from lscbench.model.signal import max_sensing_snr
from solvers.lambda_fit import beamform


def calibrate(scenario: Scenario, n_episodes: int, seed: int = 0, progress: bool = True) -> dict:
    """Per-episode arrays (dB for SNRs, bps/Hz for sum-rate) and the class of each episode."""
    s = scenario
    episodes = make_episodes(s, n_episodes, seed=seed, split="eval")
    Hc, hs = straight_flight_channels(s, episodes)
    leak, rate = [], []
    for i in tqdm(range(n_episodes), desc="episodes", disable=not progress, file=sys.stderr):
        beams = beamform(Hc[i : i + 1], hs[i : i + 1], s, lam=0.0)
        leak.append(beams.avg_snr[0])
        rate.append(float(np.sum(beams.rate)))
    leak = np.array(leak)
    best = np.mean(max_sensing_snr(hs, s.p_max_w, s.noise_gbs_w, s.sensing_gain_lin), axis=-1)
    goal = s.snr_min_lin
    classes = np.where(leak >= goal, "free", np.where(best >= goal, "binding", "infeasible"))
    return {
        "leak_db": linear_to_db(leak),
        "max_db": linear_to_db(best),
        "sum_rate": np.array(rate),
        "classes": classes,
    }


def describe(name: str, values: np.ndarray, unit: str) -> str:
    """``name: median M (10–90 %: A to B) unit``."""
    p10, p50, p90 = np.percentile(values, [10, 50, 90])
    return f"{name:<34} median {p50:8.2f}  (10-90 %: {p10:8.2f} to {p90:8.2f}) {unit}"


def main(argv: list[str] | None = None) -> int:
    parser = OneLineParser(prog="python -m lscbench.calibrate", description=__doc__.splitlines()[0])
    parser.add_argument("--scenario", default="default", help="preset name or .toml file")
    parser.add_argument("--set", action="append", default=[], metavar="FIELD=VALUE")
    parser.add_argument("--episodes", type=int, default=30, help="eval episodes (>= 1)")
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    try:
        scenario = scenario_with_overrides(args.scenario, args.set)
        if args.episodes < 1:
            raise ConfigError(f"--episodes: must be an integer >= 1, got {args.episodes}")
        if args.seed < 0:
            raise ConfigError(f"--seed: must be an integer >= 0, got {args.seed}")
    except ConfigError as exc:
        return report_error(exc)
    s = scenario
    out = calibrate(s, args.episodes, args.seed)
    gain = s.sensing_gain_db
    print(f"scenario {args.scenario}: G_s = {gain:g} dB, Gamma_min = {s.snr_min:g} dB, {args.episodes} eval episodes, "
          "straight flights")
    print(describe("rate-only beams, average SNR", out["leak_db"], "dB"))
    print(describe("  the same without G_s", out["leak_db"] - gain, "dB"))
    print(describe("maximum average SNR", out["max_db"], "dB"))
    print(describe("  the same without G_s", out["max_db"] - gain, "dB"))
    print(describe("rate-only sum-rate", out["sum_rate"], "bps/Hz per episode"))
    counts = Counter(out["classes"].tolist())
    shares = ", ".join(f"{k} {100 * counts.get(k, 0) / args.episodes:.0f} %" for k in ("free", "binding", "infeasible"))
    verdict = counts.most_common(1)[0][0]
    print(f"Gamma_min is {verdict} ({shares} of episodes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
