"""The README's targets line counts distinct sweep points: the base scenario is in every sweep
and counts once."""
from wpmec_bringup.experiments import met_by_point
from wpmec_sim.config import make_config

SWEEPS = {"devices": ("world.num_devices", [20, 40]), "aps": ("world.num_aps", [4, 5]),
          "uavs": ("world.num_uavs", [4, 5])}


def row(sweep, value, met):
    return {"sweep": sweep, "value": value, "mural": 1.0, "bound": 1.0, "worst": 1.0,
            "rotation": 1.0, "greedy": 1.0, "violations": 0.0, "met": met == "yes"}


def test_base_point_counts_once_and_others_by_sweep_and_value():
    base = make_config({})   # M = 40, 4 APs, U = 4
    rows = [row("devices", 20, "no"), row("devices", 40, "yes"), row("aps", 4, "yes"),
            row("aps", 5, "yes"), row("uavs", 4, "yes"), row("uavs", 5, "no")]
    met = met_by_point(rows, SWEEPS, base)
    assert met == {("devices", 20): False, "base": True, ("aps", 5): True,
                   ("uavs", 5): False}
    # another base scenario: M = 20 is then the shared point
    met = met_by_point([row("devices", 20, "yes"), row("devices", 40, "no"),
                        row("aps", 4, "yes")], SWEEPS,
                       make_config({"world": {"num_devices": 20}}))
    assert met == {"base": True, ("devices", 40): False}
