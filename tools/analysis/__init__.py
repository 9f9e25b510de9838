"""``mintime analyze``: flight logs (MCAP) into figures, plots, CSV and an HTML report.

log_reader (streaming MCAP, cut files) → flight_data (numpy series) → metrics (the
figures) → summary (the JSON dict, the terminal text); plots, csv_export, html_report
write the files; cli is the subcommand.
"""
