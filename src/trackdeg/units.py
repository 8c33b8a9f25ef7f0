"""Unit conversions, in one place.

trackdeg computes in SI units (m, s, kg, N, J); files, tables and the store use the units a
track engineer reads (km/h, kN, MN/m, kNs/m, km). Every conversion in the package multiplies
or divides by one of these factors, named for what it converts, so that a reader sees the unit
change where it happens: ``speed_kmh = speed * KMH_PER_M_PER_S``.
"""

from __future__ import annotations

#: km/h per m/s: 1 m/s = 3.6 km/h.
KMH_PER_M_PER_S = 3.6
#: m/s per km/h (the factor the input schemas and case files multiply by).
M_PER_S_PER_KMH = 1.0 / KMH_PER_M_PER_S
#: N per kN.
N_PER_KN = 1e3
#: N/m per MN/m (stiffness).
N_PER_M_PER_MN_PER_M = 1e6
#: Ns/m per kNs/m (damping).
NS_PER_M_PER_KNS_PER_M = 1e3
#: m per km.
M_PER_KM = 1e3
#: Pa per GPa.
PA_PER_GPA = 1e9
#: days per year (yearly scores: per-day axle counts x 365).
DAYS_PER_YEAR = 365.0


def kmh_to_m_per_s(speed_kmh: float) -> float:
    """Speed [km/h] -> [m/s]: times :data:`M_PER_S_PER_KMH`, exactly as the input files and case
    files are converted (a division by 3.6 differs by one ulp at 140 and 300 km/h)."""
    return speed_kmh * M_PER_S_PER_KMH


def m_per_s_to_kmh(speed: float) -> float:
    """Speed [m/s] -> [km/h], rounded to 1e-9 km/h so that 300/3.6*3.6 reads 300, not
    300.00000000000006."""
    return round(speed * KMH_PER_M_PER_S, 9)
