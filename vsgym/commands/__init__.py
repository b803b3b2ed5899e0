"""Sub-commands of the ``vsgym`` command line, one module each."""
