"""Command line: thin commands that parse options and call the layers below."""
