"""matplotlib without a display: the one place that picks the Agg backend (imported lazily by the plotting
functions of evaluate.py, calibration.py, bench.py and learning_curve.py, so that numpy-only uses need no
matplotlib)."""


def pyplot():
    """``matplotlib.pyplot`` with the non-interactive Agg backend selected."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt
