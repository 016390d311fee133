"""The built-in scenarios (``scenarios/*.toml``) and drone models (``*.xml``), shipped as package data of
``swarm.assets``; :mod:`swarm.scenario` finds them with :mod:`importlib.resources`."""
