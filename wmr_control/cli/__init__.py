"""The `wmr` command and the console entries: argument types, subcommands, printing and exit
codes."""
