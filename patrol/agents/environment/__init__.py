"""The environment agent: patrol state from ground-station messages, orders to blocks and waypoints."""
