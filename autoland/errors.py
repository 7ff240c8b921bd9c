"""The root of every error autoland raises on purpose: `except AutolandError` catches what the
project itself reports (a bad file, a bad packet, a lost link), and nothing else."""


class AutolandError(Exception):
    """An error autoland raises on purpose, with a message meant for the user."""
