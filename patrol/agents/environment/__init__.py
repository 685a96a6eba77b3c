"""The environment agent: a link-neutral tracker (aircraft states -> events; orders -> commands) and the
Paparazzi link around it (ground messages -> aircraft states; commands -> blocks/waypoints)."""
