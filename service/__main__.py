"""``python -m service``: run the HTTP service with settings from the environment."""

from . import serve

serve()
