"""Physical constants of bridgegen, each in one place (SI in kN, m, s, t).

``G`` is the acceleration of gravity that "a PGA of 0.3 g" means throughout (record scaling,
design spectra, figures, the default of a topology's ``g`` parameter): 9.81 m/s^2, the value
of physics.md and of the reference paper. ``G_STANDARD`` is the standard gravity in which
PEER NGA AT2 files give their accelerations (9.80665 m/s^2 exactly).
"""
G = 9.81              # m/s^2
G_STANDARD = 9.80665  # m/s^2
