"""One router per domain; ``carewatch.api.app`` mounts them under ``/api/v1``."""
