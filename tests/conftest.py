import os
import sys

# tests import helpers (e.g. reference.py) from this folder
sys.path.insert(0, os.path.dirname(__file__))
os.environ.setdefault("MPLBACKEND", "Agg")
