"""What a model folder is, without loading it: ``mmintent info``, ``mmintent --version``, and
where a folder's settings differ from the code's defaults (``stale_settings``, which keeps the
bundled model current)."""

from __future__ import annotations

from dataclasses import asdict
from pathlib import Path
from typing import Any

from mmintent.bundled import BUNDLE_FILE, BUNDLED_DIR, SEED
from mmintent.core.errors import ModelError
from mmintent.core.jsonfiles import read_json

# entries of config.json that are not settings: sizes learned from the data, and records of
# what training did
NOT_SETTINGS = {"model_config": ("num_features", "dense_dim"),
                "training": ("best_epoch", "best_valid_accuracy", "preset", "augmented_texts",
                             "augmented_scene_rows", "entity_labelled_texts",
                             "unnamed_receptacle_rows")}  # what training did, not settings


def folder_preset(config: dict[str, Any]) -> str | None:
    """The settings preset a folder was trained with: its record, or for a folder from
    before presets existed, the paper's (what the defaults were then)."""
    from mmintent.models.registry import PAPER_PRESET

    return config.get("training", {}).get("preset", PAPER_PRESET)


def bundle_info(model_dir: str | Path = BUNDLED_DIR) -> dict[str, Any]:
    """The provenance in ``model_dir/bundle.json``; ModelError when it is missing or bad."""
    path = Path(model_dir) / BUNDLE_FILE
    if not path.is_file():
        raise ModelError(f"{path}: missing (the bundled model is rebuilt with "
                         "scripts/build_bundled_model.py)")
    info = read_json(path, error=ModelError)
    if not isinstance(info, dict):
        raise ModelError(f"{path}: expected a JSON object")
    return info


def default_settings(model: str, preset: str | None = None) -> dict[str, dict[str, Any]]:
    """The feature, model and training settings ``mmintent train --model MODEL [--preset
    PRESET]`` uses."""
    from mmintent.models.registry import get_model
    from mmintent.training.training import resolved_defaults

    spec = get_model(model)
    features, model_updates, training = resolved_defaults(model, preset)
    return {"features": asdict(features),
            "model_config": {**asdict(spec.config_class()), **model_updates},
            "training": asdict(training)}


def _added_later() -> dict[str, dict[str, Any]]:
    from mmintent.models.diet_config import ADDED_MODEL_SETTINGS
    from mmintent.models.features import ADDED_FEATURE_SETTINGS
    from mmintent.training.config import ADDED_TRAIN_SETTINGS

    return {"features": ADDED_FEATURE_SETTINGS, "model_config": ADDED_MODEL_SETTINGS,
            "training": ADDED_TRAIN_SETTINGS}


def stale_settings(config: dict[str, Any], seed: int = SEED) -> list[str]:
    """Where a model folder's ``config.json`` content differs from what training its model
    with the code's default settings (no preset) and ``seed`` gives, e.g.
    ``["training.epochs: 16 -> 20"]``; empty when it is current. The sizes learned from the
    data are not compared, nor settings added since the folder was written that hold the
    value of the behaviour from before them."""
    import json

    def plain(value: Any) -> Any:  # tuples and lists alike, as JSON has them
        return json.loads(json.dumps(value))

    added = _added_later()
    wanted = plain(default_settings(config["model"]))
    wanted["training"]["seed"] = seed
    wanted["model_config"]["mask_seed"] = seed
    differences = []
    for section, settings in wanted.items():
        have = config.get(section, {})
        for key in sorted(set(settings) | set(have)):
            if key in NOT_SETTINGS.get(section, ()):
                continue
            if key not in have and key in added.get(section, {}) \
                    and settings.get(key) == added[section][key]:
                continue
            if key not in have or key not in settings or have[key] != settings[key]:
                differences.append(f"{section}.{key}: {have.get(key, '(missing)')!r} -> "
                                   f"{settings.get(key, '(not a setting)')!r}")
    return differences


def model_info(model_dir: str | Path | None = None, compare_defaults: bool = True
               ) -> dict[str, Any]:
    """What is known of a model folder (default: the bundled one) without loading it: its
    name, settings, seed, validation score and format from ``config.json``, and with
    ``bundle.json`` its training data, test scores and the code that built it. Only JSON is
    read (no torch), except that ``compare_defaults`` lists where the settings differ from the
    code's defaults (``stale_settings``), which imports the model registry."""
    folder = Path(model_dir) if model_dir is not None else BUNDLED_DIR
    if not folder.is_dir():
        raise ModelError(f"{folder}: no such model folder")
    path = folder / "config.json"
    if not path.is_file():
        raise ModelError(f"{path}: missing (expected a model folder written by mmintent train)")
    config = read_json(path, error=ModelError)
    sections = ("model", "format_version", "features", "model_config", "training")
    if not isinstance(config, dict) or config.get("format") != "mmintent-model" \
            or not all(key in config for key in sections):
        raise ModelError(f"{path}: not the config.json of an mmintent model (expected "
                         f"format 'mmintent-model' and {', '.join(sections)})")
    training = config["training"]
    info: dict[str, Any] = {
        "model": config["model"],
        "directory": str(folder),
        "bundled": folder.resolve() == BUNDLED_DIR.resolve(),
        "format_version": config["format_version"],
        "weights_layout": _weights_layout(config["format_version"]),
        "size_bytes": sum(p.stat().st_size for p in folder.iterdir() if p.is_file()),
        "seed": training.get("seed"),
        "best_epoch": training.get("best_epoch"),
        "best_valid_accuracy": training.get("best_valid_accuracy"),
        "settings": {key: config[key] for key in ("features", "model_config", "training")},
        "stale_settings": (stale_settings(config, training.get("seed", SEED))
                           if compare_defaults else None),
        "preset": folder_preset(config),
        "trained_by": config.get("mmintent_version"),
    }
    calibration = folder / "calibration.json"
    if calibration.is_file():
        fitted = read_json(calibration, error=ModelError)
        if isinstance(fitted, dict):
            info["calibration"] = {key: fitted.get(key) for key in
                                   ("temperature", "thresholds", "targets")}
            info["calibration"]["detector"] = (folder / "out_of_scope.json").is_file()
            valid = fitted.get("valid")
            info["calibration"]["valid_accuracy"] = (valid.get("accuracy")
                                                     if isinstance(valid, dict) else None)
    if (folder / BUNDLE_FILE).is_file():
        bundle = bundle_info(folder)
        info.update(data=bundle.get("data"), test=bundle.get("test"), code=bundle.get("code"))
    return info


def _weights_layout(version: Any) -> str:
    """The layout of model.safetensors in format ``version`` (compact since 3)."""
    if isinstance(version, bool) or not isinstance(version, int):
        return "unknown"
    return "compact" if version >= 3 else "dense"


def render_info(info: dict[str, Any]) -> str:
    """``model_info`` as ``mmintent info`` prints it."""
    def share(value: Any) -> str:
        return f"{value:.4f}" if isinstance(value, int | float) else "not recorded"

    where = "bundled with the package" if info["bundled"] else "model folder"
    model = info["settings"]["model_config"]
    features = info["settings"]["features"]
    training = info["settings"]["training"]
    lines = [f"model:          {info['model']} ({where}: {info['directory']})"]
    data = info.get("data")
    if data:
        splits = ", ".join(f"{name} {split['instances']:,}" for name, split
                           in data["splits"].items())
        lines += [f"trained on:     {data['source']}",
                  f"                {data['annotations']:,} annotations of "
                  f"{data['trajectories']:,} trajectories; instances: {splits} (prepare "
                  f"seed {data['prepare']['seed']}, augmentation {data['prepare']['augment_pct']:g} %)"]
    else:
        lines.append("trained on:     not recorded (bundle.json is written for the bundled model)")
    dense = f"spaCy {features['spacy_model']} vectors" if features["dense"] else "no dense vectors"
    architecture = (f"transformer {model['transformer_layers']} x {model['transformer_size']}, "
                    f"{model['num_heads']} heads, " if "transformer_size" in model else "")
    lines.append(f"settings:       {architecture}{dense}; at most {training['epochs']} epochs, "
                 f"learning rate {training['learning_rate']:g}")
    stale = info["stale_settings"]
    if stale is not None:
        settings = "the code's default settings"
        lines.append(f"                {settings} for {info['model']}" if not stale else
                     f"                differ from {settings}: {'; '.join(stale)}")
    lines.append(f"seed:           {info['seed']}")
    answered = (info.get("calibration") or {}).get("valid_accuracy")
    if model.get("feasible_intents") and isinstance(answered, (int, float)):
        lines.append(f"valid accuracy: {share(info['best_valid_accuracy'])} in training (best "
                     f"epoch {info['best_epoch']}); {share(answered)} as it answers, choosing "
                     "among the intents the scene allows")
    else:
        lines.append(f"valid accuracy: {share(info['best_valid_accuracy'])} "
                     f"(best epoch {info['best_epoch']})")
    test = info.get("test")
    if test:
        lines.append(f"test accuracy:  {share(test['accuracy'])}; macro F1 {share(test['f1'])}, "
                     f"multi-intent accuracy {share(test['multi_intent_accuracy'])} "
                     f"({test['n_rows']:,} rows of the environment-disjoint test split)")
    else:
        lines.append("test accuracy:  not recorded (mmintent evaluate measures it)")
    fitted = info.get("calibration")
    if fitted and isinstance(fitted.get("thresholds"), dict):
        thresholds = fitted["thresholds"]
        lines.append(f"decisions:      calibrated on valid: temperature "
                     f"{share(fitted.get('temperature'))}; ask below a confidence of "
                     f"{share(thresholds.get('ask'))}, refuse at an out-of-scope score of "
                     f"{share(thresholds.get('refuse'))}"
                     + (" or more (the out-of-scope detector)" if fitted.get("detector") else ""))
    else:
        lines.append("decisions:      not calibrated (mmintent calibrate fits them)")
    lines.append(f"code:           {info.get('code') or info['trained_by'] or 'not recorded'}")
    lines.append(f"folder:         format {info['format_version']} ({info['weights_layout']} "
                 f"weights), {info['size_bytes'] / 1e6:.2f} MB")
    return "\n".join(lines)


def version_text() -> str:
    """``mmintent --version``: the package's version and the bundled model it ships."""
    from mmintent import __version__

    try:
        info = model_info(compare_defaults=False)
    except ModelError as error:
        return f"mmintent {__version__}\nbundled model: unavailable ({error})"
    test = (info.get("test") or {}).get("accuracy")
    accuracy = f"test accuracy {test:.4f}, " if isinstance(test, float) else ""
    return (f"mmintent {__version__}\nbundled model: {info['model']}, seed {info['seed']}, "
            f"{accuracy}built by mmintent {info.get('code') or info['trained_by']} "
            "('mmintent info' tells more)")
