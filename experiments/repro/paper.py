"""The paper's numbers that the reproduction's tables stand beside: Table 1 (success), Table 5
(MetaWorld returns), Table 2 (locomotion returns), Tables 3, 6 and 7 (segment against state
weights, MLP against transformer) and Table 8 (the behaviour levels of its data)."""

from __future__ import annotations

# The paper's Table 1 (success %, mean over 10 seeds), every task and method at 50 and 500 preferences:
# (50, 500) of each of PAPER_METHODS in turn (PAWS-MLP is `paws`, PAWS (Trans.) `paws-transformer`).
PAPER_METHODS = ("bc", "piql", "cpl", "cpl-kl", "pt", "dppo", "paws-transformer", "paws")
PAPER_ROWS = {
    "button-press-v3": (69, 67, 72, 77, 70, 87, 67, 86, 71, 77, 15, 15, 80, 84, 82, 82),
    "door-open-v3": (48, 52, 52, 83, 36, 71, 44, 77, 62, 87, 15, 15, 70, 96, 65, 98),
    "drawer-open-v3": (54, 60, 58, 71, 53, 79, 56, 78, 45, 71,  9, 13, 44, 74, 40, 75),
    "faucet-close-v3": (51, 66, 59, 80, 53, 64, 48, 63, 59, 85, 22, 32, 67, 87, 68, 87),
    "lever-pull-v3": (36, 44, 31, 38, 28, 46, 29, 47, 34, 47,  6,  4, 28, 58, 30, 55),
    "peg-insert-side-v3": (33, 48, 31, 78, 32, 68, 27, 67, 33, 80,  1,  1, 24, 81, 23, 82),
    "plate-slide-v3": (47, 50, 50, 74, 42, 65, 42, 65, 55, 78, 17, 10, 48, 74, 49, 78),
    "push-back-v3": (25, 37, 23, 43, 25, 45, 18, 43, 25, 48,  4,  3, 26, 56, 24, 53),
    "sweep-into-v3": (30, 58, 35, 66, 26, 66, 31, 64, 31, 66,  9,  9, 35, 74, 36, 74),
    "window-close-v3": (69, 91, 78, 97, 64, 85, 59, 83, 86, 96, 29, 35, 94, 98, 91, 99),
}
PAPER = {task: {algo: (row[2 * i], row[2 * i + 1]) for i, algo in enumerate(PAPER_METHODS)}
         for task, row in PAPER_ROWS.items()}


# The paper's Table 5 (mean episode return, MetaWorld): (50, 500) of each of PAPER_RETURN_METHODS in turn.
PAPER_RETURN_METHODS = ("piql", "cpl", "cpl-kl", "paws-transformer", "paws")
PAPER_RETURN_ROWS = {
    "button-press-v3": (1423, 1593, 1443, 1598, 1416, 1581, 1356, 1568, 1583, 1722),
    "door-open-v3": (870, 1593, 970, 1598, 762, 1581, 822, 1568, 1294, 1819),
    "drawer-open-v3": (1508, 1562, 1463, 1626, 1472, 1646, 1481, 1617, 1104, 1634),
    "faucet-close-v3": (1516, 1692, 1599, 1900, 1516, 1662, 1449, 1661, 1696, 1997),
    "lever-pull-v3": (366, 426, 343, 406, 347, 450, 338, 467, 350, 462),
    "peg-insert-side-v3": (882, 1281, 670, 1511, 836, 1426, 814, 1463, 505, 1545),
    "plate-slide-v3": (1049, 1156, 1095, 1582, 950, 1395, 955, 1344, 1070, 1548),
    "push-back-v3": (312, 484, 270, 607, 261, 629, 203, 584, 363, 872),
    "sweep-into-v3": (410, 1001, 475, 1117, 325, 1142, 439, 1128, 463, 1326),
    "window-close-v3": (1095, 1371, 1198, 1530, 1015, 1371, 982, 1358, 1373, 1572),
}
PAPER_RETURNS = {task: {algo: (row[2 * i], row[2 * i + 1]) for i, algo in enumerate(PAPER_RETURN_METHODS)}
                 for task, row in PAPER_RETURN_ROWS.items()}

# The paper's Table 2 (average episode return, locomotion): (50, 500) of each of PAPER_METHODS in turn.
PAPER_TABLE2_ROWS = {
    "HalfCheetah-v5": (1019, 1085, 1029, 1031, 998, 950, 998, 948, 945, 968, -90, -97, 1063, 1483, 810, 1630),
    "Hopper-v5": (456, 401, 397, 571, 391, 398, 451, 405, 500, 552, 40, 74, 484, 563, 512, 637),
    "Walker2d-v5": (167, 266, 116, 947, 119, 446, 123, 476, 150, 726, 35, 32, 208, 997, 235, 1023),
}
PAPER_TABLE2 = {task: {algo: (row[2 * i], row[2 * i + 1]) for i, algo in enumerate(PAPER_METHODS)}
                for task, row in PAPER_TABLE2_ROWS.items()}

# Table 3's four cells: segment or state weights, the MLP or the transformer advantage model.
TABLE3_CELLS = ("paws", "paws-transformer", "paws-state", "paws-state-transformer")
# The paper's Table 6 (50 preferences) and Table 7 (500), success %: (50, 500) of each of TABLE3_CELLS in turn.
PAPER_TABLE67_ROWS = {
    "button-press-v3": (82, 82, 80, 84, 72, 75, 74, 78),
    "door-open-v3": (65, 98, 70, 96, 40, 82, 42, 64),
    "drawer-open-v3": (39, 75, 44, 74, 22, 59, 31, 66),
    "faucet-close-v3": (68, 87, 67, 87, 64, 71, 60, 73),
    "lever-pull-v3": (30, 55, 28, 58, 16, 56, 32, 55),
    "peg-insert-side-v3": (23, 82, 24, 81, 19, 68, 20, 55),
    "plate-slide-v3": (49, 78, 48, 74, 37, 54, 45, 52),
    "push-back-v3": (24, 53, 26, 56, 17, 44, 19, 36),
    "sweep-into-v3": (36, 74, 34, 74, 33, 67, 34, 63),
    "window-close-v3": (91, 99, 94, 98, 79, 91, 80, 91),
}
PAPER_TABLE67 = {task: {algo: (row[2 * i], row[2 * i + 1]) for i, algo in enumerate(TABLE3_CELLS)}
                 for task, row in PAPER_TABLE67_ROWS.items()}
# The paper's Table 3: each cell's mean over the ten tasks, (50, 500).
PAPER_TABLE3 = {"paws": (51, 78), "paws-transformer": (52, 78), "paws-state": (40, 67), "paws-state-transformer": (44, 63)}

# The paper's Table 8 (step, return, success) for its four policies of each MetaWorld task.
PAPER_TABLE8: dict[str, list[tuple[str, int, float]]] = {
    "button-press-v3": [("40k", 509, 15.9), ("70k", 1335, 72.7), ("150k", 1320, 73.8), ("240k", 1709, 95.9)],
    "door-open-v3": [("30k", 462, 2.0), ("50k", 708, 41.0), ("70k", 1314, 83.0), ("830k", 1994, 100.0)],
    "drawer-open-v3": [("210k", 1279, 8.08), ("270k", 1535, 61.0), ("290k", 1640, 76.3), ("350k", 1786, 91.3)],
    "faucet-close-v3": [("30k", 849, 0.93), ("60k", 1346, 36.1), ("90k", 1451, 50.8), ("140k", 2124, 98.1)],
    "lever-pull-v3": [("30k", 204, 0.0), ("190k", 265, 23.3), ("300k", 382, 51.5), ("640k", 720, 80.0)],
    "peg-insert-side-v3": [("340k", 735, 3.59), ("390k", 1201, 32.5), ("410k", 1507, 85.8), ("480k", 1760, 96.7)],
    "plate-slide-v3": [("50k", 487, 9.21), ("60k", 448, 8.11), ("120k", 1543, 78.1), ("250k", 2006, 99.0)],
    "push-back-v3": [("280k", 47, 11.5), ("290k", 102, 20.1), ("410k", 573, 57.4), ("600k", 1622, 97.1)],
    "sweep-into-v3": [("50k", 142, 0.11), ("150k", 490, 52.0), ("300k", 1176, 81.0), ("910k", 1958, 97.0)],
    "window-close-v3": [("30k", 240, 4.52), ("70k", 669, 47.9), ("80k", 906, 13.8), ("120k", 1524, 98.8)],
}
