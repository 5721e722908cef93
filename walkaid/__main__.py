from walkaid.cli import entry

entry()
