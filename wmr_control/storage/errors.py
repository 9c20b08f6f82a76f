"""The storage layer's error, in a module of its own: the ``wmr`` command catches it for every
subcommand without loading the bag readers (rosbags) that raise it."""


class BagError(Exception):
    """A bag that cannot be used; the message says why in one line."""
