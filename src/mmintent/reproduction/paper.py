"""The paper's numbers and claims that a reproduction is checked against (its Tables 3 and 4
and the ranking of its findings)."""

from __future__ import annotations

TABLE3_ORDER = ("majority", "mlp", "diet", "mlp-m", "diet-m")  # the paper's row order
FINDING_ORDER = ("diet-m", "mlp-m", "diet", "mlp", "majority")  # the claimed ranking

# The paper's Table 3 (Ac, Pr, Re, F1); its Majority row is the class's own P/R/F1.
PAPER_TABLE3 = {
    "majority": (0.142, 0.142, 1.0, 0.248),
    "mlp": (0.451, 0.379, 0.374, 0.333),
    "diet": (0.591, 0.409, 0.508, 0.429),
    "mlp-m": (0.929, 0.931, 0.929, 0.930),
    "diet-m": (0.985, 0.982, 0.984, 0.983),
}
# The paper's Table 4: DIET-M by share of augmented train annotations, and the multi row.
PAPER_TABLE4 = {
    0.0: (0.630, 0.529, 0.607, 0.545),
    10.0: (0.921, 0.927, 0.923, 0.925),
    50.0: (0.952, 0.947, 0.944, 0.945),
    100.0: (0.985, 0.982, 0.984, 0.983),
}
PAPER_TABLE4_MULTI = (0.981, 0.974, 0.976, 0.973)
PAPER_DIET_M_ACCURACY = 0.985
