"""The built-in procedural scenario suite (maps made in code, simulated traffic, a careful
expert): the embedded default data of the project. Public entry points are in ``suite``."""
