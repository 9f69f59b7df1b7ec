"""One ``APIRouter`` per resource: health, plans, maps, trains."""
