"""Stability of the benchmark bicycle's upright straight running against speed, from its URDF:
the real (and imaginary) parts of the eigenvalues of gm.linearize beside the published points
of Meijaard et al. (2007), Table 2, and the weave and capsize speeds by root finding.

    python examples/bicycle_stability.py [--quick] [--output docs/figures/bicycle_stability.png]
"""

import argparse
from pathlib import Path

import numpy as np
from scipy.optimize import brentq

import geomech as gm

# Meijaard et al. (2007), Table 2: weave (Re, Im), capsize and castering at v = 0..10 m/s
TABLE_2 = {
    0: [(-5.53094371765393, 0), (-3.13164324790656, 0), (3.13164324790656, 0), (5.53094371765393, 0)],
    1: [(3.52696170990070, 0.80774027519930), (-3.13423125066578, 0), (-7.11008014637442, 0)],
    2: [(2.68234517512745, 1.68066296590675), (-3.07158645641514, 0), (-8.67387984831735, 0)],
    3: [(1.70675605663975, 2.31582447384325), (-2.63366137253667, 0), (-10.35101467245920, 0)],
    4: [(0.41325331521125, 3.07910818603206), (-1.42944427361326, 0), (-12.15861426576447, 0)],
    5: [(-0.77534188219585, 4.46486771378823), (-0.32286642900409, 0), (-14.07838969279822, 0)],
    6: [(-1.52644486584142, 5.87673060598709), (-0.00406690076970, 0), (-16.08537123098026, 0)],
    7: [(-2.13875644258362, 7.19525913329805), (0.10268170574766, 0), (-18.15788466125262, 0)],
    8: [(-2.69348683581097, 8.46037971396931), (0.14327879765713, 0), (-20.27940894394569, 0)],
    9: [(-3.21675402252485, 9.69377351531791), (0.15790184030917, 0), (-22.43788559040858, 0)],
    10: [(-3.72016840437287, 10.90681139476287), (0.16105338653172, 0), (-24.62459635017404, 0)],
}


def eigenvalues(bike, v):
    """The shape eigenvalues of upright running at ``v`` (at v = 0 without the speed family's zero)."""
    lam = gm.linearize(bike, *bike.upright(v)).shape_eigenvalues
    return lam if v > 0 else lam[np.abs(lam) > 1e-6]


def main(quick: bool = False, output=None) -> dict:
    bike = gm.models.benchmark_bicycle()
    speeds = np.linspace(0.0, 10.0, 11 if quick else 201)
    spectra = [np.sort_complex(eigenvalues(bike, v)) for v in speeds]

    def weave(v):
        lam = eigenvalues(bike, v)
        return lam[np.abs(lam.imag) > 1e-6].real.max()

    def capsize(v):
        lam = eigenvalues(bike, v)
        return lam[np.abs(lam.imag) <= 1e-6].real.max()

    v_weave, v_capsize = brentq(weave, 4.0, 5.0, xtol=1e-13), brentq(capsize, 6.0, 7.0, xtol=1e-13)
    errors = []
    for v, published in TABLE_2.items():
        ref = np.array([complex(a, b) for a, b in published] + [complex(a, -b) for a, b in published if b])
        lam = np.sort_complex(eigenvalues(bike, float(v)))
        errors.append(float(np.max(np.abs(lam - np.sort_complex(ref)) / np.abs(np.sort_complex(ref)))))
    result = {"weave_speed": v_weave, "capsize_speed": v_capsize, "table_2_relative_error": max(errors)}
    print("benchmark bicycle from its URDF (gm.models.benchmark_bicycle, gm.linearize):")
    print(f"  weave speed   {v_weave:.12f} m/s  (published 4.2923825363)")
    print(f"  capsize speed {v_capsize:.12f} m/s  (published 6.0242620154)")
    print(f"  Table 2, v = 0..10 m/s: largest relative error {max(errors):.2e}")
    if output is not None:
        _figure(speeds, spectra, v_weave, v_capsize, Path(output))
        result["figure"] = str(output)
        print(f"  figure: {output}")
    return result


def _figure(speeds, spectra, v_weave, v_capsize, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7.0, 4.6), dpi=120)
    width = max(len(s) for s in spectra)
    re = np.full((len(speeds), width), np.nan)
    im = np.full((len(speeds), width), np.nan)
    for i, lam in enumerate(spectra):
        re[i, :lam.size], im[i, :lam.size] = lam.real, np.abs(lam.imag)
    for j in range(width):
        ax.plot(speeds, re[:, j], ".", ms=2.5, color="tab:blue", label="Re, gm.linearize" if j == 0 else None)
        oscillating = np.where(im[:, j] > 1e-6, im[:, j], np.nan)
        ax.plot(speeds, oscillating, ".", ms=2.5, color="tab:orange", label="|Im|, gm.linearize" if j == 0 else None)
    first = True
    for v, published in TABLE_2.items():
        for a, b in published:
            ax.plot(v, a, "o", mfc="none", mec="k", ms=6, label="Meijaard et al. (2007), Table 2" if first else None)
            first = False
            if b:
                ax.plot(v, b, "o", mfc="none", mec="k", ms=6)
    ax.axvspan(v_weave, v_capsize, color="tab:green", alpha=0.12, label=f"stable: {v_weave:.4f} - {v_capsize:.4f} m/s")
    ax.axhline(0.0, color="0.5", lw=0.8)
    ax.set(xlim=(0, 10), ylim=(-10, 10), xlabel="forward speed v (m/s)", ylabel="eigenvalue (1/s)",
           title="Benchmark bicycle from its URDF: upright straight running")
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="11 speeds instead of 201")
    parser.add_argument("--output", default=None, help="write the figure (PNG) there")
    args = parser.parse_args()
    main(args.quick, args.output)
