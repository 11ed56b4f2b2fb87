"""The seed paper's reported final returns (MuJoCo -v2, 1M steps, 5 seeds), transcribed in spec section 5.

``TABLE1[(algo, coop)][env_family] = (mean, std)``; ``TABLE2`` likewise for the ablations. Cells the spec
marks uncertain carry a ``?`` in ``UNCERTAIN``; "Our N-Step (II)" is missing from the paper.
"""

ENVS = ("HalfCheetah", "Hopper", "Walker2d", "Ant")
# The variants each table compares, the base of its differences first: Table 1 Our X (I) and (II) against X,
# Table 2 the ablations against Our X (I).
TABLE_VARIANTS = {1: ("none", "I", "II"), 2: ("I", "actor", "critic")}


def _row(*cells):
    return dict(zip(ENVS, cells))


TABLE1 = {
    ("cal", "none"): _row((10917.53, 1572.43), (2851.58, 765.56), (4907.03, 412.98), (1750.45, 1332.22)),
    ("cal", "I"): _row((11689.88, 832.88), (3529.85, 260.04), (4821.53, 502.77), (4221.99, 367.92)),
    ("cal", "II"): _row((11794.23, 736.08), (3387.95, 317.24), (5167.02, 586.97), (3655.29, 801.47)),
    ("gd3", "none"): _row((10129.37, 919.5), (3393.59, 380.03), (4587.67, 382.88), (2440.6, 1328.12)),
    ("gd3", "I"): _row((11035.36, 780.56), (3492.58, 286.27), (4755.85, 438.69), (2975.79, 1026.03)),
    ("gd3", "II"): _row((11187.56, 324.69), (3715.83, 101.42), (4824.78, 521.37), (414.06, 639.46)),
    ("darc", "none"): _row((11407.27, 345.22), (3430.68, 304.6), (445.27, 582.1), (2609.13, 2195.72)),
    ("darc", "I"): _row((10532.1, 1591.81), (3285.55, 379.85), (4736.18, 804.62), (3336.28, 945.68)),
    ("darc", "II"): _row((11503.32, 323.28), (3605.08, 134.12), (5183.03, 590.83), (3896.48, 913.17)),
    ("sd3", "none"): _row((10830.78, 597.55), (2882.37, 886.78), (4052.61, 339.26), (1176.52, 1247.96)),
    ("sd3", "I"): _row((10607.72, 1078.74), (3428.79, 350.96), (4336.35, 541.24), (362.71, 273.28)),
    ("sd3", "II"): _row((10831.12, 290.83), (3442.23, 324.014), (4094.11, 440.12), (2756.46, 764.43)),
    ("osq", "none"): _row((11682.6, 305.21), (3255.49, 913.34), (4385.93, 642.3), (4286.98, 1224.85)),
    ("osq", "I"): _row((11112.59, 489.87), (3491.6, 175.18), (5095.08, 355.33), (5649.59, 308.16)),
    ("osq", "II"): _row((11223.74, 630.23), (3333.12, 526.59), (5019.34, 683.04), (5556.08, 287.76)),
    ("pc", "none"): _row((11565.49, 318.99), (2564.56, 800.23), (4715.21, 432.07), (3842.94, 1010.5)),
    ("pc", "I"): _row((10842.41, 311.09), (3502.57, 137.45), (4835.24, 518.26), (5080.99, 918.24)),
    ("pc", "II"): _row((11458.97, 418.0), (2730.55, 706.18), (4090.49, 515.31), (5512.54, 449.47)),
    ("sw", "none"): _row((11051.35, 835.13), (2665.98, 836.71), (3790.18, 1256.97), (1796.96, 655.34)),
    ("sw", "I"): _row((12078.74, 485.44), (3137.91, 581.12), (3928.44, 751.13), (1494.72, 564.73)),
    ("sw", "II"): _row((12091.58, 441.79), (2535.24, 762.39), (3866.72, 762.83), (1908.97, 541.95)),
    ("mc", "none"): _row((10216.53, 887.95), (2842.6, 848.36), (4067.06, 368.5), (4008.76, 1084.86)),
    ("mc", "I"): _row((12146.75, 386.0), (3307.54, 531.67), (4748.73, 488.4), (1981.49, 345.45)),
    ("mc", "II"): _row((11314.11, 646.23), (3408.04, 295.1), (4906.55, 497.48), (2578.92, 403.54)),
    ("nstep", "none"): _row((9997.67, 507.3), (3303.43, 387.69), (4043.92, 620.2), (4837.39, 111.23)),
    ("nstep", "I"): _row((11296.47, 655.26), (2748.11, 915.87), (4958.77, 1022.57), (5481.1, 336.03)),
}
TABLE2 = {
    ("cal", "I"): TABLE1[("cal", "I")],
    ("cal", "actor"): _row((10803.54, 2040.74), (3099.21, 790.79), (4308.35, 358.03), (2772.72, 744.53)),
    ("cal", "critic"): _row((11385.36, 399.34), (3171.47, 585.42), (4419.47, 516.02), (3278.33, 1120.44)),
    ("mc", "I"): TABLE1[("mc", "I")],
    ("mc", "actor"): _row((11499.04, 952.45), (3190.57, 432.46), (4101.6, 743.19), (2107.74, 527.67)),
    ("mc", "critic"): _row((11555.08, 681.24), (2788.35, 720.81), (4600.22, 440.05), (2286.06, 1121.8)),
}
UNCERTAIN = {
    ("darc", "none", "HalfCheetah"),
    ("darc", "I", "HalfCheetah"),
    ("darc", "none", "Walker2d"),
    ("gd3", "II", "Ant"),
    ("sd3", "I", "Ant"),
    ("sd3", "II", "HalfCheetah"),
    ("sd3", "II", "Hopper"),
    ("sd3", "II", "Ant"),
}


def lookup(algo: str, coop: str, family: str):
    """(mean, std, uncertain) of the paper's cell, or None."""
    cell = TABLE1.get((algo, coop), TABLE2.get((algo, coop), {})).get(family)
    if cell is None:
        return None
    return cell[0], cell[1], (algo, coop, family) in UNCERTAIN


# Published learning-curve points drawn beside ours where a run's budget reaches them:
# {(algo, coop, env_family): [(step, mean, std, label)]}. The TD3 paper (Fujimoto et al. 2018, its learning
# curves on MuJoCo v1 with 10 seeds and its own settings: 400-300, batch 100); HalfCheetah's reward and
# episode length are the same in v5. Only the points this repository could check are listed.
CURVE_POINTS = {
    ("td3", "none", "HalfCheetah"): [(100_000, 5514.0, 584.0, "TD3 paper (v1, 10 seeds), eval at 100k")],
}
# Published statistics of a whole cell at a budget, which a report tests its seeds against where they ran
# with the source's settings: {(algo, coop, env_family, steps): (settings, [(first, last, mean, std over
# seeds, seeds, label)])}, the per-seed statistic being the mean of its evaluations at steps first..last
# (inclusive). The TD3 paper's, as above, with its 400-300 networks and batch 100.
REFERENCES = {
    ("td3", "none", "HalfCheetah", 100_000): (
        {"hidden": [400, 300], "batch_size": 100},
        [
            (90_000, 100_000, 5403.0, 471.0, 10, "TD3 paper (v1): each seed's mean evaluation in [90k, 100k]"),
            (100_000, 100_000, 5514.0, 584.0, 10, "TD3 paper (v1): evaluation at 100k"),
        ],
    ),
}


def curve_points(algo: str, coop: str, family: str, budget: int) -> list:
    """Published (step, mean, std, label) points for a panel, those within ``budget`` steps; the seed paper's
    final return (Table 1 or 2, -v2) at 1M when the budget is 1M."""
    points = [p for p in CURVE_POINTS.get((algo, coop, family), []) if p[0] <= budget]
    ref = lookup(algo, coop, family)
    if ref is not None and budget >= 1_000_000:
        points.append((1_000_000, ref[0], ref[1], "seed paper (-v2), final return"))
    return points
