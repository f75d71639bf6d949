"""The reproduction grid: named plans and budgets, and the runner that trains every run of a plan."""
