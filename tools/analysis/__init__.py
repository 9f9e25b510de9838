"""``mintime analyze``: flight logs (MCAP) into figures, plots, CSV and an HTML report.

log_reader (streaming MCAP, cut files; tlog_reader, ulog_reader for the others) →
topic (a channel as columns: int64 times, payloads in a payload_store, decoded into the
columns asked for) → flight_data (numpy series) → metrics (the figures) → summary (the
JSON dict, the terminal text); plots, csv_export, html_report write the files; cli is the
subcommand.
"""
