"""The rescue desk: a web page where a rescue team sees every station's alarms live, with the evidence.

`Desk` ties together the SQLite store (`store`), the MQTT subscriber (`subscriber`), the web server
(`server`) and the page (`page`). Start it with `dronelight desk`.
"""
from .app import Desk
from .store import DeskStore, meaning_of

__all__ = ["Desk", "DeskStore", "meaning_of"]
