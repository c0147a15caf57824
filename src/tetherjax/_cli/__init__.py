"""The ``tetherjax`` command line."""
