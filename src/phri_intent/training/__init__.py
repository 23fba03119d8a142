"""Training the learned predictors: configs and presets, the one epoch loop, the trainers.

``fit`` (:func:`~phri_intent.training.fit.fit`: the one way to fit every learned kind,
registered in one place, the residual calibration a step of it), ``config``
(:class:`~phri_intent.training.config.TrainConfig`, presets as TOML files), ``loop`` (the
epoch loop, optimiser and augmentation both trainers share), ``window``
(:func:`~phri_intent.training.window.train_model`), ``streaming``
(:func:`~phri_intent.training.streaming.train_streaming`) and ``transfer``
(:func:`~phri_intent.training.transfer.finetune`, the recipe
:class:`~phri_intent.training.transfer.FinetuneConfig`). Trainers take and return
predictor objects; loading a checkpoint is :mod:`phri_intent.predict.load`'s job.
"""
