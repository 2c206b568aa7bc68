"""The service's JSON contract: the request models (built per app, since their limits are
settings), the response models and the error shape every non-2xx answer has. The OpenAPI
document at ``/openapi.json`` is generated from these classes.

No ``from __future__ import annotations`` here: pydantic and FastAPI read the annotations.
"""

from collections.abc import Sequence
from typing import Annotated, Any, Literal

from pydantic import AfterValidator, BaseModel, ConfigDict, Field, model_validator

from mmintent.core.inputs import command_problem
from mmintent.serving.scene import DEFAULT_MAX_OBJECTS, SceneFeatures, scene_model

# ---- response contract -------------------------------------------------------------------

class IntentScore(BaseModel):
    """An intent and its confidence, as in Rasa's /model/parse."""

    name: str = Field(description="intent name, its actions joined by '+'",
                      examples=["RotateAgent+PickUpObject"])
    confidence: float = Field(ge=0.0, le=1.0)


class PlanStep(BaseModel):
    """One action of the plan with its arguments (see docs/scene-format.md, Plans)."""

    action: str = Field(examples=["RotateAgent"])
    args: dict[str, Any] = Field(examples=[{"toward": "Book", "degrees": 95}])
    text: str = Field(examples=["RotateAgent(toward=Book, degrees=95)"])


class ParseResponse(BaseModel):
    """The answer for one command."""

    text: str
    decision: Literal["act", "ask", "refuse", "stop"] = Field(
        description="act: run the plan; ask: in scope but unsure (intent nlu_fallback, the "
                    "ranking lists the candidates); refuse: out of scope (intent out_of_scope); "
                    "stop: the command says stop or wait (intent stop); in a room also ask "
                    "when the room does not say which object the command means")
    reason: str = Field(description="why the decision is not act ('' for act), ready to be "
                                    "said to the person")
    intent: IntentScore
    intent_ranking: list[IntentScore] = Field(description="best first")
    entities: list[dict[str, Any]] = Field(
        description="the objects the words name, shaped as Rasa's entities (entity: target, "
                    "receptacle or origin; value, start, end, confidence_entity, extractor) "
                    "plus object_type (null where the words name no known type): by the "
                    "model's entity head (extractor DIETClassifier) for every command where "
                    "the model has one, else by the names table's rules (NamesTable) for a "
                    "room scene and empty otherwise")
    actions: list[PlanStep] = Field(description="the plan, in order")
    plan: str = Field(description="the plan as text",
                      examples=["RotateAgent(toward=Book, degrees=95), PickUpObject(Book)"])
    grounded: bool = Field(description="true when the plan comes from a scene (object types, "
                                       "signed turns), false from features only")
    grounding: dict[str, Any] | None = Field(
        default=None, description="for a room: the target, receptacle and origin objects "
                                  "({id, type} or null), the rule that chose each, and the "
                                  "candidates where the room does not say which")
    out_of_scope_score: float | None = Field(
        ge=0.0, le=1.0, description="the out-of-scope detector's score (null when the model "
                                    "folder has no detector)")
    features: list[float] = Field(description="the 4 scene features the model saw")
    notes: list[str] = Field(description="what the plan could not know or found odd")


class BatchResponse(BaseModel):
    results: list[ParseResponse] = Field(description="one answer per item, in order")


class ErrorDetail(BaseModel):
    field: str = Field(description="dotted path of the field at fault, e.g. scene.agent.x")
    message: str
    type: str = Field(description="pydantic's error type")


class ErrorResponse(BaseModel):
    error: str = Field(description="invalid_request | invalid_json | ...")
    message: str = Field(description="what is wrong, naming the field(s)")
    details: list[ErrorDetail] = Field(default_factory=list)


class HealthResponse(BaseModel):
    status: str = Field(examples=["ok"])
    model: str = Field(examples=["diet-m"])
    pid: int = Field(description="the process that answered: with serve --workers N, one of "
                                 "N workers, each with counts of its own")
    uptime_s: float
    answered: int = Field(description="commands answered since start-up")
    model_calls: int = Field(description="model calls they took (concurrent requests share "
                                         "calls: mmintent.serving.microbatching)")
    batch_items_in_flight: int = Field(description="/parse/batch items admitted and not yet "
                                                   "answered (over the cap a batch gets 503)")


class ModelInfo(BaseModel):
    name: str
    uses_scene: bool
    directory: str
    config: dict[str, Any] = Field(description="the model's scalar settings")
    answer_path: str = Field(
        description="what answers /parse: onnxruntime (the NumPy answer path with its encoder "
                    "compiled), numpy, or torch (mmintent.models.answer)")


class VersionResponse(BaseModel):
    package: str
    version: str
    model: ModelInfo
    speech: dict[str, Any] | None = Field(
        description="the recogniser of /parse/audio, null when the service has none")


# ---- request contract --------------------------------------------------------------------

class RequestThresholds(BaseModel):
    """Thresholds for this request only; an absent one is the model folder's."""

    model_config = ConfigDict(strict=True, extra="forbid")

    ask: float | None = Field(default=None, ge=0.0, le=1.0, allow_inf_nan=False,
                              description="ask when the calibrated top confidence is below this")
    refuse: float | None = Field(default=None, ge=0.0, le=1.0, allow_inf_nan=False,
                                 description="refuse when the out-of-scope score is at least "
                                             "this")


def _not_blank(text: str) -> str:
    problem = command_problem(text, max_chars=None)  # the length is the model's Field rule
    if problem is not None:
        raise ValueError(problem)
    return text


def request_models(max_text_chars: int, max_batch: int,
                   max_objects: int = DEFAULT_MAX_OBJECTS
                   ) -> tuple[type[BaseModel], type[BaseModel]]:
    """The request models (parse, batch) for the given limits."""
    RoomScene = scene_model(max_objects)
    command = Annotated[
        str,
        Field(strict=True, max_length=max_text_chars,
              description=f"the spoken command as text, 1 to {max_text_chars} characters",
              examples=["pick up the book"]),
        AfterValidator(_not_blank),
    ]

    class ParseRequest(BaseModel):
        """A command with its scene, or with the scene's 4 features."""

        model_config = ConfigDict(strict=True, extra="forbid", json_schema_extra={"examples": [
            {"text": "pick up the book",
             "scene": {"agent": {"x": 0.0, "z": 0.0, "heading_deg": 0.0}, "holding": False,
                       "target": {"type": "Book", "x": 0.3, "z": -0.1},
                       "receptacle": {"type": "Shelf", "x": -1.5, "z": 2.0}}},
            {"text": "pick up the book", "features": [0.32, 2.5, 2.77, 108.4]},
        ]})

        text: command
        scene: RoomScene | None = Field(  # type: ignore[valid-type]
            default=None, description="the scene: a room, or the command's two objects (or "
                                      "give features)")
        features: SceneFeatures | None = Field(
            default=None, description="the 4 scene features (or give scene)")
        thresholds: RequestThresholds | None = Field(
            default=None, description="ask / refuse thresholds for this request, in [0, 1]")

        # the schema says what the validator below enforces: a scene or features, not both
        model_config["json_schema_extra"]["oneOf"] = [
            {"required": ["scene"], "not": {"required": ["features"]}},
            {"required": ["features"], "not": {"required": ["scene"]}},
        ]

        @model_validator(mode="after")
        def _one_context(self) -> "ParseRequest":
            if self.scene is None and self.features is None:
                raise ValueError("give a scene or the 4 scene features: neither was given")
            if self.scene is not None and self.features is not None:
                raise ValueError("give a scene or the 4 scene features, not both")
            return self

    class BatchRequest(BaseModel):
        """Up to ``max_batch`` commands, answered in order."""

        model_config = ConfigDict(strict=True, extra="forbid")

        items: list[ParseRequest] = Field(min_length=1, max_length=max_batch,
                                          description=f"1 to {max_batch} requests")

    return ParseRequest, BatchRequest


def error_response(status: int, error: str, message: str, details: Sequence[dict] = ()):
    """A JSONResponse of ``status`` in the error shape (``ErrorResponse``)."""
    from fastapi.responses import JSONResponse

    body = ErrorResponse(error=error, message=message, details=list(details))
    return JSONResponse(status_code=status, content=body.model_dump())
