"""Random valid bridge layouts (as dicts) for property-based tests and benchmarks."""
import copy
import tomllib

from conftest import WON

BASE = tomllib.loads(WON.read_text())


def layout(n_spans: int, bearings: list[str], footings: list[bool], variant_laws: bool = False) -> dict:
    """A bridge of ``n_spans`` spans on abutments A1 / A2 and n_spans - 1 piers.

    ``bearings[i]`` in {"FM", "MF", "FF", "EE"}: fixed/movable at the left/right end of span i
    (E: elastomeric spring); ``footings[j]``: pier j on a flexible footing (else fixed base).
    """
    d = copy.deepcopy({k: v for k, v in BASE.items() if k not in ("units", "spans", "joints", "variants")})
    d["model"] = dict(d["model"])
    d["model"].pop("default_variant", None)
    d["model"]["name"] = f"bridge{n_spans}"
    d["laws"]["elastomeric"] = {"type": "kelvin", "k": 2.0e4, "c": 50.0}
    units = [{"name": "A1", "type": "abutment", "mass": "m_A", "backfill": "backfill"}]
    for j in range(n_spans - 1):
        u = {"name": f"P{j + 1}", "type": "pier", "cap_mass": "m_cap", "pier": "pier", "height": "L_pier"}
        if footings[j]:
            u["footing"] = {"mass": "m_ftg", "inertia": "J_ftg", "sway": "footing_sway", "rocking": "footing_rocking"}
        units.append(u)
    units.append({"name": "A2", "type": "abutment", "mass": "m_A", "backfill": "backfill"})
    law = {"F": "fixed_bearing", "M": "movable_bearing", "E": "elastomeric"}
    spans = []
    for i in range(n_spans):
        spans.append({"name": f"S{i + 1}", "mass": "m_span", "left": units[i]["name"], "right": units[i + 1]["name"],
                      "bearings": [law[bearings[i][0]], law[bearings[i][1]]]})
    joints = [{"between": [f"S{i + 1}", f"S{i + 2}"], "gap": "gap", "law": "pounding"} for i in range(n_spans - 1)]
    if bearings[0][0] == "M":
        joints.insert(0, {"between": ["A1", "S1"], "gap": "gap", "law": "pounding"})
    if bearings[-1][1] == "M":
        joints.append({"between": [f"S{n_spans}", "A2"], "gap": "gap", "law": "pounding"})
    d.update(units=units, spans=spans, joints=joints)
    return d
