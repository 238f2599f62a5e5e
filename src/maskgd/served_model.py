"""The file MLflow logs as the ``maskgd`` pyfunc's code (models from code: no pickled Python object)."""

import mlflow

from maskgd.serving import MaskGDModel

mlflow.models.set_model(MaskGDModel())
