"""The ground station on the bus: the client of the bridges, recorders, the router and its certificates."""
