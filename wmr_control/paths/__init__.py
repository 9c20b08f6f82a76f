"""Reference paths, the carrot's clock along them, goals and progress."""
