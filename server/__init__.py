"""The console's server: settings, create_app, live sessions, the study record, the API."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("handover-console")
except PackageNotFoundError:  # running from a source tree without an install
    __version__ = "0.0.0+source"
