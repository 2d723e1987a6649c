"""Layer 0, configuration: scenario files to validated dataclasses (``scenario``), inheritance and
overrides, plug-in import paths (``plugins``) and where shipped files live (``files``). No physics."""
