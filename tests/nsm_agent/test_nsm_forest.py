"""nsm_agent.forest: all-trees-at-once prediction, bit for bit scikit-learn's."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("sklearn")

from sklearn.ensemble import HistGradientBoostingClassifier, HistGradientBoostingRegressor

from nsm_agent.forest import CompiledForest, UnsupportedForestError
from nsm_agent.model import resolve_model_dir


def _data(seed: int, n: int = 3000, features: int = 7):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, features))
    y = np.sin(3 * X[:, 0]) + X[:, 1] * X[:, 2] + 0.1 * rng.normal(size=n)
    X[rng.random(X.shape) < 0.08] = np.nan  # missing values take each split's learned side
    return X, y


def _rows(seed: int, features: int = 7):
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(120, features)) * 1.5
    X[rng.random(X.shape) < 0.1] = np.nan
    X[::29] = np.nan  # rows with nothing known
    return X


@pytest.mark.parametrize("n_rows", [1, 3, 5, 64, 120])
def test_regressor_predictions_are_scikit_learns_bit_for_bit(n_rows):
    X, y = _data(0)
    model = HistGradientBoostingRegressor(max_iter=120, max_depth=8, learning_rate=0.1, random_state=0).fit(X, y)
    forest = CompiledForest(model)
    rows = _rows(1)
    for start in range(0, len(rows), n_rows):
        chunk = rows[start:start + n_rows]
        assert np.array_equal(forest.predict(chunk), model.predict(chunk))


def test_classifier_probabilities_and_classes_are_scikit_learns_bit_for_bit():
    X, y = _data(2)
    labels = np.where(y > 0.2, "done", "going")
    model = HistGradientBoostingClassifier(max_iter=80, random_state=0).fit(X, labels)  # unbounded depth
    forest = CompiledForest(model)
    rows = _rows(3)
    assert np.array_equal(forest.predict_proba(rows), model.predict_proba(rows))
    assert np.array_equal(forest.predict(rows), model.predict(rows))
    for row in rows[:50]:
        assert np.array_equal(forest.predict_proba(row[None]), model.predict_proba(row[None]))


def test_multiclass_sums_each_class_column():
    X, y = _data(4)
    labels = np.digitize(y, [-0.5, 0.5])
    model = HistGradientBoostingClassifier(max_iter=40, random_state=0).fit(X, labels)
    forest = CompiledForest(model)
    assert forest.per_iteration == 3
    rows = _rows(5)
    assert np.array_equal(forest.predict_proba(rows), model.predict_proba(rows))


def test_the_shipped_models_give_the_same_numbers():
    from nsm_agent.perception.model import BlockPerception
    from nsm_agent.skills.library import SkillLibrary

    model_dir = resolve_model_dir(None)
    if not (model_dir / "perception").is_dir():
        pytest.skip("no shipped model")
    rng = np.random.default_rng(6)
    perception = BlockPerception.load(model_dir / "perception")
    for regressor in perception.regressors:
        rows = rng.normal(size=(200, regressor.n_features_in_)) * 0.5
        rows[rng.random(rows.shape) < 0.05] = np.nan
        assert np.array_equal(CompiledForest(regressor).predict(rows), regressor.predict(rows))
    library = SkillLibrary.load(model_dir / "skills")
    for substep, classifier in library.terminations.items():
        rows = rng.normal(size=(200, classifier.n_features_in_))
        assert np.array_equal(library.compiled_termination(substep).predict_proba(rows),
                              classifier.predict_proba(rows))


def test_unfitted_categorical_and_misshapen_input_are_refused():
    with pytest.raises(UnsupportedForestError, match="not fitted"):
        CompiledForest(HistGradientBoostingRegressor())
    rng = np.random.default_rng(7)
    X = np.column_stack([rng.integers(0, 4, 500), rng.normal(size=500)])
    y = X[:, 0] + X[:, 1]
    categorical = HistGradientBoostingRegressor(max_iter=10, categorical_features=[0], random_state=0).fit(X, y)
    with pytest.raises(UnsupportedForestError, match="categorical"):
        CompiledForest(categorical)
    forest = CompiledForest(HistGradientBoostingRegressor(max_iter=5, random_state=0).fit(X[:, 1:], y))
    with pytest.raises(ValueError, match="rows of 1 features"):
        forest.predict(X)
    with pytest.raises(UnsupportedForestError, match="regressor"):
        forest.predict_proba(X[:, 1:])
