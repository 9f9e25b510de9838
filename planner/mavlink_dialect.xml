<?xml version="1.0"?>
<!--
  What planner/mavlink_dialect.py gives pymavlink's mavgen on top of pymavlink 2.4.50's
  common.xml, for the one dialect the vehicle (sim) and the companion (bridge) speak.
  Each <message> here whose name is in common.xml replaces that message; every other one
  is added. mavlink_dialect.py refuses a replacement that does not keep every base field,
  in order, adding fields only after <extensions/> (so its CRC_EXTRA and base wire layout
  are the base message's), and an addition with the id of a message of common.xml
  or of the files it includes.

  Types, names, order and attributes are upstream's, from MAVLink's common.xml
  (https://github.com/mavlink/mavlink/blob/de1e078a/message_definitions/v1.0/common.xml);
  the descriptions are short summaries.

  Replaced: the plan-id extension fields of the mission protocol ("Detecting Mission/Plan
  Changes", https://mavlink.io/en/services/mission.html), which pymavlink's common.xml
  lacks: MISSION_CURRENT's mission_id, fence_id and rally_points_id, and the opaque_id of
  MISSION_COUNT and MISSION_ACK.

  Added: the messages of the events and component-metadata services
  (https://mavlink.io/en/services/events.html,
  https://mavlink.io/en/services/component_information.html). PX4 says why it refuses a
  command, fails over or warns in EVENT messages (for most of them it sends no
  STATUSTEXT), and names where the definitions that turn an event id and its argument
  bytes into text are in its COMPONENT_METADATA; the companion reads them, the vehicle
  sends none. Upstream marks the events messages <wip/>, which mavgen leaves out of what
  it generates (so pymavlink's common has none of them): the mark is not repeated here.
  Their enum attributes are left out (those enums are not in pymavlink's common either);
  the wire is the same.
-->
<mavlink>
  <messages>
    <!-- replaced: the plan ids -->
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
    <!-- added: events and component metadata -->
    <message id="397" name="COMPONENT_METADATA">
      <description>Where the component's general metadata file is (a MAVLink FTP URI, maybe xz-compressed), and its CRC; sent on MAV_CMD_REQUEST_MESSAGE.</description>
      <field type="uint32_t" name="time_boot_ms" units="ms">Timestamp (time since system boot).</field>
      <field type="uint32_t" name="file_crc">CRC32 of the general metadata file.</field>
      <field type="char[100]" name="uri">MAVLink FTP URI for the general metadata file (COMP_METADATA_TYPE_GENERAL), zero terminated.</field>
    </message>
    <message id="410" name="EVENT">
      <description>An event: its id (as defined in the component metadata), when it happened, a sequence number, log levels and argument bytes.</description>
      <field type="uint8_t" name="destination_component">Component ID</field>
      <field type="uint8_t" name="destination_system">System ID</field>
      <field type="uint32_t" name="id">Event ID (as defined in the component metadata)</field>
      <field type="uint32_t" name="event_time_boot_ms" units="ms">Timestamp (time since system boot when the event happened).</field>
      <field type="uint16_t" name="sequence">Sequence number.</field>
      <field type="uint8_t" name="log_levels">Log levels: 4 bits MSB: internal, 4 bits LSB: external (Emergency = 0 ... Warning = 4, Notice = 5, Info = 6, Debug = 7, Protocol = 8, Disabled = 9).</field>
      <field type="uint8_t[40]" name="arguments">Arguments (depend on event ID).</field>
    </message>
    <message id="411" name="CURRENT_EVENT_SEQUENCE">
      <description>The latest event sequence number of a component, broadcast regularly (to find dropped events).</description>
      <field type="uint16_t" name="sequence">Sequence number.</field>
      <field type="uint8_t" name="flags">Flag bitset (1: a sequence reset has happened, e.g. a reboot).</field>
    </message>
    <message id="412" name="REQUEST_EVENT">
      <description>Request one or more events to be sent again.</description>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
      <field type="uint16_t" name="first_sequence">First sequence number of the requested event.</field>
      <field type="uint16_t" name="last_sequence">Last sequence number of the requested event.</field>
    </message>
    <message id="413" name="RESPONSE_EVENT_ERROR">
      <description>Response to a REQUEST_EVENT in case of an error (the event is not available anymore).</description>
      <field type="uint8_t" name="target_system">System ID</field>
      <field type="uint8_t" name="target_component">Component ID</field>
      <field type="uint16_t" name="sequence">Sequence number.</field>
      <field type="uint16_t" name="sequence_oldest_available">Oldest sequence number still available after the one requested.</field>
      <field type="uint8_t" name="reason">Error reason (0: unavailable).</field>
    </message>
  </messages>
</mavlink>
