"""The contract every process shares: configuration, vehicle, scenarios, protocol constants, MAVLink I/O,
signing, binary logs and the Zenoh keys. Imports nothing of ``onboard``, ``bridge``, ``sitl`` or ``gcs``."""
