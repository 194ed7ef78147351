"""Artefacts passed between stages (rho, linear, gains): their schemas, provenance, checked
loading and atomic writing. The only code that knows an artefact's array and meta names."""
