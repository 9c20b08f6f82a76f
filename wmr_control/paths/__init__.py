"""Reference paths, the carrot's clock along them, goals and progress."""

# The paths' names (``reference.PATHS``'s keys, tested equal): what the command line offers
# before numpy and the paths load.
PATH_NAMES = ("circle", "lemniscate", "line", "mixed", "square")
