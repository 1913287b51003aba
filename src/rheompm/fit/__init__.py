"""Fitting the unified viscosity model to measured rheology (`rheompm fit`, docs/rheometer.md "Fitting"):
data.py reads and checks the CSV files, model.py predicts each test type, solve.py does the weighted
least squares, intervals and identifiability, report.py writes fit.json, material.toml and the plots."""
from .data import TEST_TYPES, Dataset, read_dataset
from .model import MODELS, PARAMETERS, ParameterSpace
from .solve import FitResult, fit

__all__ = ["TEST_TYPES", "Dataset", "read_dataset", "MODELS", "PARAMETERS", "ParameterSpace", "FitResult", "fit"]
