"""``/trains``: stored train configurations."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter, Depends, Request, Response
from fastapi.concurrency import run_in_threadpool

from trailerplan._parse import parse_text
from trailerplan.errors import InvalidTrainError
from trailerplan.kinematics.train import train_from_mapping, train_to_mapping
from trailerplan.service.deps import RuntimeDep, require_api_key
from trailerplan.service.schemas import TrainListOut, TrainOut

router = APIRouter(prefix="/trains", tags=["trains"], dependencies=[Depends(require_api_key)])


_SPEC = {"type": "object", "description": "a train spec (every key: docs/trains.md)"}
# The spec as JSON, or as the YAML file it usually is (examples/*.yaml): the guard
# (service/guards.py) takes exactly these two types.
_TRAIN_BODY = {
    "requestBody": {
        "required": True,
        "content": {"application/json": {"schema": _SPEC}, "application/yaml": {"schema": _SPEC}},
    }
}


@router.post(
    "",
    status_code=201,
    response_model=TrainOut,
    summary="Store a train configuration",
    openapi_extra=_TRAIN_BODY,
)
async def post_train(request: Request, rt: RuntimeDep) -> TrainOut:
    """Validate a train spec (every key: docs/trains.md), sent as JSON or YAML, and store it.

    ``curl -H 'Content-Type: application/yaml' --data-binary @examples/tugger3.yaml .../trains``
    """
    yaml_body = request.headers.get("content-type", "").split(";", 1)[0].strip().lower() == "application/yaml"
    # The body is already within max_body_bytes (middleware); YAML aliases are refused.
    spec = parse_text(
        await request.body(), "yaml" if yaml_body else "json", InvalidTrainError, source="train"
    )
    train = rt.admission.train(spec, source="train")
    rt.require_space()
    clean = train_to_mapping(train)
    ident = await run_in_threadpool(rt.store.add_train, train.name, clean)
    return TrainOut(id=ident, name=train.name, spec=clean)


@router.get("", response_model=TrainListOut, summary="Stored trains")
def list_trains(rt: RuntimeDep) -> TrainListOut:
    """Every stored train, oldest first."""
    return TrainListOut(trains=[TrainOut(**t) for t in rt.store.list_trains()])


@router.get("/examples", response_model=TrainListOut, summary="The example trains shipped with trailerplan")
def example_trains() -> TrainListOut:
    """Read-only example trains (``examples/*.yaml`` in the repository); ids are ``example:NAME``."""
    return TrainListOut(
        trains=[TrainOut(id=f"example:{t['name']}", name=t["name"], spec=t) for t in _examples()]
    )


def _examples() -> list[dict[str, Any]]:
    from importlib.resources import files

    from trailerplan._parse import parse_text
    from trailerplan.errors import InvalidTrainError

    folder = files("trailerplan.service") / "trains"
    specs = []
    for entry in sorted(folder.iterdir(), key=lambda e: e.name):
        if entry.name.endswith(".yaml"):
            raw = parse_text(entry.read_bytes(), "yaml", InvalidTrainError, source=entry.name)
            specs.append(train_to_mapping(train_from_mapping(raw, source=entry.name)))
    return specs


@router.get("/{train_id}", response_model=TrainOut, summary="One stored train")
def get_train(train_id: str, rt: RuntimeDep) -> TrainOut:
    """A stored train by id."""
    spec = rt.store.train(train_id)
    return TrainOut(id=train_id, name=str(spec.get("name", "")), spec=spec)


@router.delete("/{train_id}", status_code=204, response_class=Response, summary="Delete a train")
def delete_train(train_id: str, rt: RuntimeDep) -> Response:
    """Delete a stored train."""
    rt.store.delete_train(train_id)
    return Response(status_code=204)
