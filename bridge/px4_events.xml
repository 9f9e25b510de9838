<?xml version="1.0"?>
<!--
  The messages of MAVLink's events and component-metadata services that pymavlink 2.4.50's
  generated common lacks: PX4 says why it refuses a command, fails over or warns in EVENT
  messages (since v1.13 it sends no STATUSTEXT for most of them), and names where the
  definitions that turn an event id and its argument bytes into text are, in its
  COMPONENT_METADATA (https://mavlink.io/en/services/events.html,
  https://mavlink.io/en/services/component_information.html).

  Types, names and order are upstream's (mavlink/mavlink message_definitions/v1.0/
  common.xml at de1e078a); the descriptions are short summaries. Upstream marks the
  events messages <wip/>, which pymavlink's mavgen leaves out of what it generates: that
  is why its common has none of them, and why the mark is not repeated here. The enum
  attributes are left out (the enums are not in pymavlink's common either); the wire is
  the same.

  Read by bridge/mavlink_dialect.py: each <message> here is added to pymavlink's
  common.xml (none of them is there, and no message there has their ids).
-->
<mavlink>
  <messages>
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
