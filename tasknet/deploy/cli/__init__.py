"""The command line: the parser, every command, the argument checks, Ctrl-C."""
