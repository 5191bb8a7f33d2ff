"""The command line: ``ssct-harness`` (:mod:`.main`), its shared flags (:mod:`.args`) and one module per subcommand (``commands/``)."""
