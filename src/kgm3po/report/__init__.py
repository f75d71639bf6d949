"""The report: tables, statistics and figures computed from run directories or their compact copies."""
