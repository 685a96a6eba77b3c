"""The environment agent: patrol state from ground-station messages -> events; orders -> blocks/waypoints."""
