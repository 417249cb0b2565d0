"""The bridge process (``python -m asmc_link.bridge``): one vehicle's MAVLink stream on the Zenoh bus, and the
bus's command and parameter queries turned into MAVLink requests with the vehicle's real answers. See
process.py for the whole picture and the module of each part."""
