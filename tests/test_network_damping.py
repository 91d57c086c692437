"""A damping ratio at network level damps the element's own oscillation by that ratio, whatever
the order of [[masses]] and the deformation's coefficients (red team J: the carried mass was the
first mass declared, its coefficient ignored: zeta on 'u1 - u2' damped by 2 zeta sqrt(k m1), on
'L*th' by L times too much). Checked on free decays: the logarithmic decrement of the element's
deformation gives zeta back."""
from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import cli, write
from generator.build.model import load_model

ZETA = 0.05


def _decrement_zeta(t, d):
    """zeta from the successive positive peaks of a free decay d(t) (parabolic peak values)."""
    i = np.nonzero((d[1:-1] > d[:-2]) & (d[1:-1] >= d[2:]) & (d[1:-1] > 0))[0] + 1
    peaks = []
    for k in i[:6]:
        a, b, c = d[k - 1], d[k], d[k + 1]
        peaks.append(b - 0.125 * (a - c) ** 2 / (a - 2 * b + c))
    delta = np.log(peaks[0] / peaks[-1]) / (len(peaks) - 1)
    return delta / np.sqrt(4 * np.pi ** 2 + delta ** 2)


def _free_decay(cm, out, v0: dict):
    p = cm.params()
    x0 = cm.init_state(p)
    for name, v in v0.items():
        x0[cm.state_names.index(name)] = v
    acc = np.zeros(2001)
    r = cm.simulate(acc, 0.005, rtol=1e-10, atol=1e-14, out_dt=1e-3, sample=[out], x0=x0, outputs=[out])
    return np.asarray(r.t), r.series(out)


ROT = """
[model]
name = "rot_{tag}"
level = "network"
[parameters]
J    = {{ value = 400.0,  unit = "t m^2" }}
k    = {{ value = 1000.0, unit = "kN/m" }}
L    = {{ value = 2.0, unit = "m" }}
zeta = {{ value = 0.05,   unit = "-" }}
[laws.sd]
type = "kelvin"
k = "k"
zeta = "zeta"
[[masses]]
name = "th"
mass = "J"
kind = "rotation"
[[elements]]
name = "spr"
law = "sd"
deformation = "{deform}"
[[outputs]]
name = "rot"
expr = "th"
unit = "rad"
"""


@pytest.mark.parametrize("deform", ["L*th", "3*L*th", "0.5*L*th"])
def test_a_scaled_deformation_is_damped_by_its_ratio(tmp_path, deform):
    """J = 400 t m^2 on a kelvin element Delta = b th (k = 1000 kN/m): the decay of th gives zeta
    = 0.05 for b = 2, 6 and 1 m (was 0.10, 0.30 and 0.05: zeta times b)."""
    tag = {"L*th": "L", "3*L*th": "three", "0.5*L*th": "half"}[deform]
    cm = load_model(write(tmp_path, "rot.toml", ROT.format(tag=tag, deform=deform)))
    t, th = _free_decay(cm, "rot", {"th_dot": 0.01})
    z = _decrement_zeta(t, th)
    assert abs(z - ZETA) < 3e-9, z                 # measured |dz| 1.8e-12-2.4e-10 (the peaks' parabolas)


TWO = """
[model]
name = "two_{tag}"
level = "network"
free_masses = true
[parameters]
m1   = {{ value = 600.0,  unit = "t" }}
m2   = {{ value = 150.0,  unit = "t" }}
k    = {{ value = 2.0e4,  unit = "kN/m" }}
zeta = {{ value = 0.05,   unit = "-" }}
[laws.link]
type = "kelvin"
k = "k"
zeta = "zeta"
{masses}
[[elements]]
name = "joint"
law = "link"
deformation = "{deform}"
[[outputs]]
name = "rel"
expr = "u1 - u2"
unit = "m"
"""
M1 = '[[masses]]\nname = "u1"\nmass = "m1"\n'
M2 = '[[masses]]\nname = "u2"\nmass = "m2"\n'


@pytest.mark.parametrize("order, deform", [("12", "u1 - u2"), ("21", "u1 - u2"), ("12", "u2 - u1")])
def test_a_link_between_two_free_masses_is_damped_by_its_ratio_in_any_order(tmp_path, order, deform):
    """Two free masses 600 t and 150 t joined by a kelvin link (k = 2e4 kN/m): their relative
    motion is one oscillator of the reduced mass 120 t, and its decay gives zeta = 0.05 whichever
    mass is declared first and whichever way the deformation is written (was 0.0707 or 0.0354:
    2 zeta sqrt(k m1), sqrt(k m2))."""
    masses = M1 + M2 if order == "12" else M2 + M1
    tag = f"{order}_{'a' if deform == 'u1 - u2' else 'b'}"
    cm = load_model(write(tmp_path, "two.toml", TWO.format(tag=tag, masses=masses, deform=deform)))
    c = dict(zip([e.name for e in cm.ir.params], cm.params()))["link.c"]
    assert abs(c - 2 * ZETA * np.sqrt(2e4 * 120.0)) < 3e-13 * c      # 154.919 kN s/m (measured equal to 3e-14)
    t, rel = _free_decay(cm, "rel", {"u1_dot": 0.02})
    z = _decrement_zeta(t, rel)
    assert abs(z - ZETA) < 3e-9, z                 # measured |dz| 3.0e-10


SDOF = (Path(__file__).resolve().parent.parent / "examples" / "networks" / "sdof.toml").read_text()


@pytest.mark.parametrize("k, why", [("k*m", "is in"), ("k + m", "adds terms of different units"), ("m/2", "is in t"),
                                    ("0.5*m", "is in t"), ("2*zeta", "is in -")])
def test_a_law_binding_of_the_wrong_unit_is_refused(tmp_path, k, why):
    """A law parameter bound to an expression of parameters is judged by their units (red team J:
    N = "m1/2", half a mass in t for a normal force in kN, ran 9.81 times too weak; 'k + m' and
    'k*m' were accepted): refused in one line naming the key, exit 2."""
    text = SDOF.replace('k = "k"\n', f'k = "{k}"\n', 1)
    assert text != SDOF
    f = write(tmp_path, "m.toml", text)
    r = cli("inspect", str(f))
    assert r.returncode == 2 and "Traceback" not in r.stderr, r.stderr
    assert "laws.spring_damper.k" in r.stderr and why in r.stderr and r.stderr.count("\n") == 1, r.stderr


@pytest.mark.parametrize("k", ["2*k", "k/2", "k*zeta", "k*1.7/m*m", "k + 100", "100*k"])
def test_a_law_binding_of_the_right_unit_or_with_a_decimal_constant_is_taken(tmp_path, k):
    """Dimensionally right expressions are taken (a number added takes the terms' unit: k + 100
    is in kN/m), and a product with a constant other than a simple factor is not judged (an
    empirical formula's constant may carry a unit: examples/won2008 L-C1 and L-C2): the bound
    stiffness is the expression's value."""
    from generator.describe import topology
    net = topology.load(write(tmp_path, "m.toml", SDOF.replace('k = "k"\n', f'k = "{k}"\n', 1)))
    vals = {p.name: p.value for p in net.params}
    e = dict(net.elements[0].params)["k"]
    bound = float(e.subs({s: vals[s.name] for s in e.free_symbols}))
    kk, zeta = vals["k"], vals["zeta"]
    want = {"2*k": 2 * kk, "k/2": kk / 2, "k*zeta": kk * zeta, "k*1.7/m*m": kk * 1.7, "k + 100": kk + 100,
            "100*k": 100 * kk}[k]
    assert abs(bound - want) < 1e-12 * want, (bound, want)


def test_a_deformation_coefficient_that_is_zero_is_refused_by_its_key(tmp_path):
    """'L*th' with L = 0 m: the element deforms with nothing and m / b^2 is infinite. Refused at
    load naming elements[0].deformation (it read "c ... of law 'sd' is nan"), and the same check
    holds for a run-time L = 0; L = 2 m runs."""
    from generator.common.errors import TopologyError
    bad = write(tmp_path, "rot0.toml", ROT.format(tag="zero", deform="L*th").replace('value = 2.0, unit = "m"',
                                                                                   'value = 0.0, unit = "m"'))
    r = cli("inspect", str(bad))
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "elements[0].deformation" in r.stderr and "the coefficient L of th is 0.0" in r.stderr, r.stderr
    cm = load_model(write(tmp_path, "rot.toml", ROT.format(tag="L", deform="L*th")))
    with pytest.raises(TopologyError, match=r"coefficient of th in the deformation of element spr = L\*\*2 is 0.0"):
        cm.simulate(np.zeros(3), 0.01, params={"L": 0.0})
    assert np.isfinite(cm.simulate(np.zeros(3), 0.01, params={"L": 1.0}).peak("rot")["absmax"])
