"""What people look at: tables, plots, Rerun recordings, and the `memoguard` command line."""
