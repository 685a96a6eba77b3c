<!DOCTYPE flight_plan SYSTEM "flight_plan.dtd">

<!--
  The patrol's flight plan: one for every drone. The environment agent moves the waypoints of a
  task, sets its settings (DL_SETTING) and jumps to its block; the simulator flies the same file.
  Block ids (from 0, the generator appends HOME last): 0 Holding point, 1 Takeoff, 2 Standby,
  3 Identify, 4 Drop, 5 Scan, 6 Land, 7 Landed, 8 HOME.
  Waypoint ids (from 1, 0 is the generated dummy): 1 HOME, 2 STDBY, 3 CLIMB, 4 EIGHT_C, 5 EIGHT_T,
  6 DROP_START, 7 DROP_TARGET, 8 DROP_END, 9 S1, 10 S2, 11 AF, 12 TD.
  Settings (DL_SETTING index): 0 eight_radius, 1 survey_grid.
  The field is MAV07's (Toulouse); `patrol run` writes a copy placed on the mission's field.
-->
<flight_plan name="patrol" lat0="43.539" lon0="1.245" alt="225" ground_alt="175" security_height="25" max_dist_from_home="1500" qfu="0">
  <waypoints>
    <waypoint name="HOME" x="100" y="8.5"/>
    <waypoint name="STDBY" x="100" y="150"/>
    <waypoint name="CLIMB" x="100" y="100"/>
    <waypoint name="EIGHT_C" x="526.5" y="96.7"/>
    <waypoint name="EIGHT_T" x="606.5" y="96.7"/>
    <waypoint name="DROP_START" x="420" y="-300"/>
    <waypoint name="DROP_TARGET" x="420" y="-180"/>
    <waypoint name="DROP_END" x="420" y="-140"/>
    <waypoint name="S1" x="1050" y="-250"/>
    <waypoint name="S2" x="1250" y="-100"/>
    <waypoint name="AF" x="100" y="-250"/>
    <waypoint name="TD" x="100" y="8.5" height="0"/>
  </waypoints>
  <variables>
    <variable var="eight_radius" init="40" type="float" min="10" max="200" step="1" shortname="eight r"/>
    <variable var="survey_grid" init="60" type="float" min="10" max="500" step="1" shortname="grid"/>
  </variables>
  <exceptions/>
  <blocks>
    <block name="Holding point">
      <attitude roll="0" throttle="0" vmode="throttle"/>
    </block>
    <block name="Takeoff" strip_button="Takeoff (wp CLIMB)" strip_icon="takeoff.png">
      <exception cond="GetPosAlt() &gt; WaypointAlt(WP_CLIMB)" deroute="Standby"/>
      <go from="HOME" wp="CLIMB" hmode="route" vmode="throttle" throttle="1.0" pitch="15"/>
    </block>
    <block name="Standby" strip_button="Standby" strip_icon="home.png">
      <circle wp="STDBY" radius="60"/>
    </block>
    <block name="Identify" strip_button="Figure 8 (wp EIGHT_C-EIGHT_T)" strip_icon="eight.png">
      <eight center="EIGHT_C" turn_around="EIGHT_T" radius="eight_radius"/>
    </block>
    <block name="Drop" strip_button="Drop (wp DROP_TARGET)">
      <go wp="DROP_START"/>
      <go from="DROP_START" wp="DROP_TARGET" hmode="route"/>
      <call fun="NavDropShoot()"/>
      <go from="DROP_TARGET" wp="DROP_END" hmode="route"/>
      <call fun="NavDropCloseHatch()"/>
      <deroute block="Standby"/>
    </block>
    <block name="Scan" strip_button="Survey (wp S1-S2)" strip_icon="survey.png">
      <survey_rectangle wp1="S1" wp2="S2" grid="survey_grid"/>
    </block>
    <block name="Land" strip_button="Land (wp AF-TD)" strip_icon="land-right.png">
      <go wp="AF"/>
      <go from="AF" wp="TD" hmode="route" vmode="glide"/>
      <deroute block="Landed"/>
    </block>
    <block name="Landed">
      <attitude roll="0" throttle="0" vmode="throttle"/>
    </block>
  </blocks>
</flight_plan>
