"""The README's test-kit example, verbatim: if this breaks, the README is wrong."""


def test_my_takeoff(asmc_vehicle):
    asmc_vehicle.command("arm")
    asmc_vehicle.command("takeoff", altitude_m=0.5)
    asmc_vehicle.wait_for("altitude", lambda s: abs(s["altitude_m"] - 0.5) < 0.05, timeout=15)
