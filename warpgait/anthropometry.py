"""Anthropometric tables (numpy only): de Leva 1996, J Biomech 29(9):1223-1230, Table 4.

Adjusted Zatsiorsky-Seluyanov segment parameters. Per segment: reference length [mm] between the named end
points, mass [% of body mass], centre of mass [% of length from the *first* (proximal/cranial) end point] and
radii of gyration [% of length] about the sagittal (antero-posterior), transverse (medio-lateral) and
longitudinal axes. Sources and the axis-naming caveat: ``shared/research/simbicon-cartwheel-identification.md`` §D.

In warpgait's frame (X left, Y up, Z forward) a standing segment's antero-posterior axis is Z, its
medio-lateral axis X and its long axis Y.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Segment:
    length_mm: float
    mass_pct: float
    com_pct: float
    r_sagittal_pct: float
    r_transverse_pct: float
    r_longitudinal_pct: float

    def length(self, scale: float) -> float:
        """Length [m] for a subject ``scale`` times the reference subject's height."""
        return self.length_mm * 1e-3 * scale


#: reference subjects' stature [m] and mass [kg]
REFERENCE = {"male": (1.741, 73.0), "female": (1.735, 61.9)}

_MALE = {
    "head": Segment(203.3, 6.94, 59.76, 36.2, 37.6, 31.2),
    "head2": Segment(242.9, 6.94, 50.02, 30.3, 31.5, 26.1),
    "trunk": Segment(531.9, 43.46, 44.86, 37.2, 34.7, 19.1),
    "upper_trunk": Segment(170.7, 15.96, 29.99, 71.6, 45.4, 65.9),
    "middle_trunk": Segment(215.5, 16.33, 45.02, 48.2, 38.3, 46.8),
    "lower_trunk": Segment(145.7, 11.17, 61.15, 61.5, 55.1, 58.7),
    "upper_arm": Segment(281.7, 2.71, 57.72, 28.5, 26.9, 15.8),
    "forearm": Segment(268.9, 1.62, 45.74, 27.6, 26.5, 12.1),
    "hand": Segment(86.2, 0.61, 79.00, 62.8, 51.3, 40.1),
    "hand2": Segment(187.9, 0.61, 36.24, 28.8, 23.5, 18.4),
    "thigh": Segment(422.2, 14.16, 40.95, 32.9, 32.9, 14.9),
    "shank": Segment(434.0, 4.33, 44.59, 25.5, 24.9, 10.3),
    "shank2": Segment(440.3, 4.33, 43.95, 25.1, 24.6, 10.2),
    # foot (heel -> toe tip): the long-axis radius is the smallest (12.4 %); the two others are
    # assigned sagittal=vertical-axis 24.5 %, transverse=medio-lateral 25.7 % (see module docstring)
    "foot": Segment(258.1, 1.37, 44.15, 24.5, 25.7, 12.4),
}

_FEMALE = {
    "head": Segment(200.2, 6.68, 58.94, 33.0, 35.9, 31.8),
    "head2": Segment(243.7, 6.68, 48.41, 27.1, 29.5, 26.1),
    "trunk": Segment(529.3, 42.57, 41.51, 35.7, 33.9, 17.1),
    "upper_trunk": Segment(142.5, 15.45, 20.77, 74.6, 50.2, 71.8),
    "middle_trunk": Segment(205.3, 14.65, 45.12, 43.3, 35.4, 41.5),
    "lower_trunk": Segment(181.5, 12.47, 49.20, 43.3, 40.2, 44.4),
    "upper_arm": Segment(275.1, 2.55, 57.54, 27.8, 26.0, 14.8),
    "forearm": Segment(264.3, 1.38, 45.59, 26.1, 25.7, 9.4),
    "hand": Segment(78.0, 0.56, 74.74, 53.1, 45.4, 33.5),
    "thigh": Segment(368.5, 14.78, 36.12, 36.9, 36.4, 16.2),
    "shank": Segment(432.3, 4.81, 44.16, 27.1, 26.7, 9.3),
    "shank2": Segment(438.6, 4.81, 43.52, 26.7, 26.3, 9.2),
    "foot": Segment(228.3, 1.29, 40.14, 27.9, 29.9, 13.9),
}

DE_LEVA = {"male": _MALE, "female": _FEMALE}


def table(sex: str) -> dict:
    """The de Leva table for ``sex`` ('male' or 'female')."""
    try:
        return DE_LEVA[sex]
    except KeyError:
        raise ValueError(f"sex must be 'male' or 'female', got {sex!r}") from None
