<?xml version="1.0"?>
<!--
  The plan-id extension fields of the MAVLink mission protocol, which pymavlink 2.4.50's
  common.xml predates ("Detecting Mission/Plan Changes",
  https://mavlink.io/en/services/mission.html). They came into the upstream
  mavlink/mavlink message_definitions/v1.0/common.xml with mavlink/mavlink#2012
  (commit 6cf005e9, "Opaque IDs for detecting plan changes"); the types, names, order
  and attributes below are upstream's (checked against upstream commit de1e078a), the
  descriptions are short summaries.

  Read by sim/mavlink/dialect.py: each <message> here replaces the message of the same
  name in pymavlink's common.xml. It keeps every base field, in order, and adds fields only
  after <extensions/>, so its CRC_EXTRA and its base wire layout are those of the base
  message (dialect.py checks this before generating).
-->
<mavlink>
  <messages>
    <message id="42" name="MISSION_CURRENT">
      <description>The current target mission item, the mission state and the on-vehicle plan ids; streamed (nominally 1 Hz) and sent after MISSION_SET_CURRENT.</description>
      <field type="uint16_t" name="seq">Sequence</field>
      <extensions/>
      <field type="uint16_t" name="total" invalid="UINT16_MAX">Total number of mission items on the vehicle; UINT16_MAX if no mission is present, 0 if not supported.</field>
      <field type="uint8_t" name="mission_state" enum="MISSION_STATE" invalid="0">Mission state machine state.</field>
      <field type="uint8_t" name="mission_mode" invalid="0">0: unknown, 1: in mission mode, 2: suspended (not in mission mode).</field>
      <field type="uint32_t" name="mission_id" invalid="0">Id of the on-vehicle mission plan (as returned in MISSION_ACK on upload); 0 if not supported or no mission.</field>
      <field type="uint32_t" name="fence_id" invalid="0">Id of the on-vehicle fence plan (as returned in MISSION_ACK on upload); 0 if not supported or no fence.</field>
      <field type="uint32_t" name="rally_points_id" invalid="0">Id of the on-vehicle rally point plan (as returned in MISSION_ACK on upload); 0 if not supported or no rally points.</field>
    </message>
    <message id="44" name="MISSION_COUNT">
      <description>The number of items: the vehicle's answer to MISSION_REQUEST_LIST, or the start of an upload.</description>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
      <field type="uint16_t" name="count">Number of mission items in the sequence</field>
      <extensions/>
      <field type="uint8_t" name="mission_type" enum="MAV_MISSION_TYPE">Mission type.</field>
      <field type="uint32_t" name="opaque_id" invalid="0">Id of the on-vehicle plan of this type (on download from the vehicle); 0 on upload, 0 if plan ids are not supported.</field>
    </message>
    <message id="47" name="MISSION_ACK">
      <description>The result of a mission operation (type=0: accepted, otherwise an error).</description>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
      <field type="uint8_t" name="type" enum="MAV_MISSION_RESULT">Mission result.</field>
      <extensions/>
      <field type="uint8_t" name="mission_type" enum="MAV_MISSION_TYPE">Mission type.</field>
      <field type="uint32_t" name="opaque_id" invalid="0">Id of the new on-vehicle plan (on upload to the vehicle); 0 on download, 0 if plan ids are not supported.</field>
    </message>
  </messages>
</mavlink>
