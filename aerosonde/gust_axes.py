"""Which gusts JSBSim's turbulence turns into the aircraft's roll and yaw gusts, by wind direction.

``python -m aerosonde.gust_axes [--seconds S]`` flies the Aerosonde in moderate MIL-F-8785C
turbulence (JSBSim's ttMilspec) heading north, once with a 5 m/s wind to the east (the
``ftc-eval robustness`` JSBSim cases) and once to the north, wings held level by a crude
roll damper, and prints per wind: the std of JSBSim's body roll and yaw gusts
(``atmosphere/p-turb-rad_sec``, ``r-turb-rad_sec``) and the correlation of the yaw gust with the
rate of the east (the body side) and north (the body x) gust velocity, and of the roll gust with
the rate of the vertical gust. FGWinds draws its velocity gusts in axes along the wind's
azimuth and rotates the roll and pitch gusts by it, so across the wind the yaw gust is the rate
of the longitudinal gust and the roll gust the rate of the vertical one; along the wind the yaw
gust is the side gust's rate (MIL-F-8785C's r_g) and the roll gust its own low-pass xi_p
(``aerosonde.linearise.rate_gusts``, the JSBSim designs' model).
"""
from __future__ import annotations

import argparse

import numpy as np

from .airframe import FT
from .jsbsim_plant import JSBSimPlant, PlantOptions


def probe(wind_ne_m_s: tuple[float, float], seconds: float = 60.0, seed: int = 0) -> dict:
    """Fly ``seconds`` at 100 Hz (the first 5 s dropped) and return the statistics above."""
    o = PlantOptions.at_sample_rate(100.0, 10, turbulence="moderate", wind_ne_m_s=wind_ne_m_s,
                                    seed=seed)
    pl = JSBSimPlant("aerosonde", o)
    f = pl.fdm
    rec = []
    for _ in range(int(round(seconds * 100.0))):
        x = pl.lateral()
        pl.hold(float(np.clip(-0.5 * x[3] - 0.1 * x[1], -0.3, 0.3)), 0.0, 10)
        rec.append([f["atmosphere/p-turb-rad_sec"], f["atmosphere/r-turb-rad_sec"],
                    f["atmosphere/turb-east-fps"] * FT, f["atmosphere/turb-north-fps"] * FT,
                    f["atmosphere/turb-down-fps"] * FT])
    r = np.array(rec)[500:]
    p, rg, ve, vn, vd = r.T

    def corr(a, b):
        return float(np.corrcoef(a[1:], np.diff(b))[0, 1])
    return {"wind_ne_m_s": wind_ne_m_s, "std_p_g": float(p.std()), "std_r_g": float(rg.std()),
            "corr_r_g_side_rate": corr(rg, ve), "corr_r_g_x_rate": corr(rg, vn),
            "corr_p_g_vertical_rate": corr(p, vd)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m aerosonde.gust_axes", description=__doc__)
    ap.add_argument("--seconds", type=float, default=60.0)
    a = ap.parse_args(argv)
    for wind, what in (((0.0, 5.0), "across (to the east)"), ((5.0, 0.0), "along (to the north)")):
        s = probe(wind, a.seconds)
        print(f"wind {what}: std p_g {s['std_p_g']:.3f} rad/s, r_g {s['std_r_g']:.3f} rad/s; "
              f"corr(r_g, side gust rate) {s['corr_r_g_side_rate']:.3f}, "
              f"corr(r_g, x gust rate) {s['corr_r_g_x_rate']:.3f}, "
              f"corr(p_g, vertical gust rate) {s['corr_p_g_vertical_rate']:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
