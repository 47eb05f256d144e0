"""The REST service around the ``sdf`` engine: ``create_app()`` in ``service.app``.

Run it with ``python -m service --host 127.0.0.1 --port 8000``; settings are ``SDF_*`` variables
(see ``service.settings``).
"""
