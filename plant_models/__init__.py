"""Plant models: the first-principles pH-neutralisation tank, excitation signals, data
generation and (in separate entry modules) their FMU adapters."""
from plant_models.errors import PlantError, PlantInputError, PlantNumericalError
from plant_models.ph_plant import PhPlant, PhPlantConfig, ph_from_invariants, steady_ph, steady_state

__all__ = [
    "PhPlant", "PhPlantConfig", "PlantError", "PlantInputError", "PlantNumericalError",
    "ph_from_invariants", "steady_ph", "steady_state",
]
