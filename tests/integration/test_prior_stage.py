"""stage=prior on tiny settings over a tiny VQ: training, token cache, checkpoints, generation."""

import csv

import numpy as np
import pytest
import torch
from omegaconf import OmegaConf

from posegpt.body import canonical_frame, matrix_to_rot6d, rot6d_to_matrix, rotate_global
from posegpt.cli.train import train
from posegpt.data.batch import MotionBatch, collate_motion
from posegpt.data.datamodule import build_datamodule
from posegpt.data.tokens import TokenDataset, cache_key, copy_seed, encode_dataset
from posegpt.errors import CheckpointError, ConfigError
from posegpt.metrics.tokens import masked_nll
from posegpt.models.gpt import MotionGPT
from posegpt.stages.loading import load_stage
from posegpt.stages.prior import PriorStage
from posegpt.utils.config import to_primitive
from tests.conftest import ROOT, TINY_DATA

TINY_PRIOR = {
    "_target_": "posegpt.models.gpt.MotionGPT",
    "width": 32,
    "num_layers": 2,
    "heads": 2,
    "head_dim": 16,
    "ff_dim": 64,
    "dropout": 0.0,
    "max_steps": 64,
    "max_frames": 128,
    "cond_dropout": 0.1,
}


def prior_fast(vq_ckpt) -> list[str]:
    return [
        *TINY_DATA,
        "stage=prior",
        f"vq_ckpt={vq_ckpt}",
        "trainer=cpu",
        "trainer.max_epochs=2",
        "trainer.limit_train_batches=3",
        "trainer.num_sanity_val_steps=0",
        "trainer.log_every_n_steps=1",
        "data.seq_len=32",
        "data.token_copies=2",
        "model.prior.num_layers=2",
        "model.prior.width=64",
        "callbacks.sample_videos.every_n_epochs=2",
        "callbacks.sample_videos.max_actions=1",
    ]


def test_prior_stage_trains_on_cached_tokens_logs_renders_and_reloads(
    compose_cfg, tmp_path, tiny_vq_ckpt
):
    tokens_dir = tmp_path / "tokens"  # its own: other tests cache tokens of other settings
    overrides = [
        *prior_fast(tiny_vq_ckpt),
        "logger=csv",
        f"stage.module.token_cache_dir={tokens_dir}",
    ]
    metrics = train(compose_cfg("train", overrides))
    for key in ("train/loss", "val/loss", "val/token_accuracy", "val/perplexity"):
        assert key in metrics, key
    assert 0 <= metrics["val/token_accuracy"] <= 1
    assert metrics["val/perplexity"] == pytest.approx(np.exp(metrics["val/loss"]), rel=1e-4)
    run = tmp_path / "run"
    with open(run / "metrics.csv") as f:
        assert {"train/loss", "val/loss", "train/lr/decay"} <= set(next(csv.reader(f)))
    assert [p.name for p in (run / "videos").glob("*.gif")] == ["samples_epoch001_walk.gif"]
    caches = list(tokens_dir.glob("tokens-*.npz"))
    assert len(caches) == 1
    with np.load(caches[0]) as cached:
        # two copies of every clip, each with the label of its own crop
        assert cached["copies"] == 2 and cached["indices"].shape[0] % 2 == 0
        assert cached["labels"].shape == cached["indices"].shape[:1]

    stage, config = load_stage(run / "checkpoints" / "last.ckpt")
    assert isinstance(stage, PriorStage) and config["stage"]["name"] == "prior"
    assert stage.gpt.num_codebooks == 2 and stage.gpt.codebook_size == 64
    # the checkpoint carries its VQ: it loads without the VQ checkpoint
    alone = PriorStage.load_from_checkpoint(
        run / "checkpoints" / "last.ckpt", vq_ckpt="/nonexistent.ckpt", weights_only=True
    )
    for key, value in stage.vq.state_dict().items():
        assert torch.equal(alone.vq.state_dict()[key], value), key
    motion = alone.sampler().sample_motions(
        torch.tensor([0, 5]), torch.tensor([21, 30]), generator=torch.Generator().manual_seed(0)
    )
    assert motion.rotmat.shape == (2, 30, 24, 3, 3) and motion.trans.shape == (2, 30, 3)

    # a prior checkpoint is not a VQ checkpoint
    with pytest.raises(CheckpointError, match="not a stage=vq one"):
        PriorStage(TINY_PRIOR, str(run / "checkpoints" / "last.ckpt"), num_classes=12)


def test_online_tokens_and_data_checks(compose_cfg, cache_dir, tiny_vq_ckpt):
    before = set((cache_dir / "tokens").glob("*")) if (cache_dir / "tokens").exists() else set()
    overrides = [
        *prior_fast(tiny_vq_ckpt),
        "logger=none",
        "data.tokens=online",
        "trainer.max_epochs=1",
        "trainer.limit_train_batches=2",
        "trainer.limit_val_batches=1",
        "callbacks.sample_videos.every_n_epochs=0",
    ]
    metrics = train(compose_cfg("train", overrides))
    assert np.isfinite(metrics["train/loss"]) and "val/loss" in metrics
    after = set((cache_dir / "tokens").glob("*")) if (cache_dir / "tokens").exists() else set()
    assert after == before  # online: nothing cached
    with pytest.raises(ConfigError, match="data.fps=25 differs from the 20"):
        train(compose_cfg("train", [*overrides, "data.fps=25"], run="fps"))
    with pytest.raises(ConfigError, match="data.seq_len=300 exceeds model.prior.max_frames=256"):
        train(compose_cfg("train", [*overrides, "data.seq_len=300"], run="long"))
    with pytest.raises(ConfigError, match="vq_ckpt"):
        train(compose_cfg("train", [o for o in overrides if "vq_ckpt" not in o], run="no_vq"))


@pytest.fixture(scope="module")
def stage_and_data(tiny_vq_ckpt, cache_dir):
    stage = PriorStage(TINY_PRIOR, str(tiny_vq_ckpt), num_classes=12).eval()
    _, config = load_stage(tiny_vq_ckpt)
    datamodule = build_datamodule(config["data"])
    return stage, datamodule


def test_token_cache_key_follows_the_vq_and_the_data(stage_and_data, tmp_path):
    stage, datamodule = stage_and_data
    train_set = datamodule.dataset("train")
    key = cache_key(stage.vq, train_set, 2, 0)
    assert cache_key(stage.vq, train_set, 2, 0) == key
    assert cache_key(stage.vq, train_set, 3, 0) != key
    assert cache_key(stage.vq, datamodule.dataset("val"), 2, 0) != key
    other = PriorStage(TINY_PRIOR, None, num_classes=12, vq_net=stage.hparams.vq_net, vq_data={})
    other.vq.load_state_dict(stage.vq.state_dict())
    assert cache_key(other.vq, train_set, 2, 0) == key
    with torch.no_grad():
        other.vq.net.input.weight.add_(1e-3)
    assert cache_key(other.vq, train_set, 2, 0) != key

    tokens = encode_dataset(train_set, stage.vq.encode, copies=2, seed=0, batch_size=37)
    path = tmp_path / "tokens.npz"
    tokens.save(path, key)
    loaded = TokenDataset.load(path, key)
    assert np.array_equal(loaded.indices, tokens.indices) and TokenDataset.load(path, "x") is None
    path.write_bytes(b"not an npz")
    assert TokenDataset.load(path, key) is None
    # a cached copy is the encoding of the crop its seed draws
    item = tokens[(5, 11)]
    crop = collate_motion([train_set[(5, copy_seed(0, 11 % 2, 5))]])
    expected, mask = stage.vq.encode(crop)
    assert torch.equal(item["indices"], expected[0, : int(mask.sum())])
    assert item["length"] == int(crop.length[0])


def test_generation_has_the_requested_lengths(stage_and_data):
    stage, _ = stage_and_data
    motion = stage.sampler().sample_motions(
        torch.tensor([3, 7]), torch.tensor([33, 50]), generator=torch.Generator().manual_seed(1)
    )
    assert motion.rotmat.shape == (2, 50, 24, 3, 3) and motion.length.tolist() == [33, 50]
    assert motion.indices.shape == (2, 25, 2)
    assert torch.equal(motion.rotmat[0, 33:], motion.rotmat[0, 32:33].expand(17, -1, -1, -1))
    with pytest.raises(ConfigError, match="exceeds what the models cover"):
        stage.sampler().sample_motions(torch.tensor([0]), torch.tensor([129]))


@pytest.mark.parametrize("frames", [1, 7])
def test_observed_frames_are_reproduced_and_continued(stage_and_data, frames):
    stage, datamodule = stage_and_data
    clip = collate_motion([datamodule.dataset("val")[2]])
    # somewhere else in the world, turned: the result must come back there
    turn = torch.tensor(0.7)
    rotmat, trans = rotate_global(
        rot6d_to_matrix(clip.rot6d[0]),
        clip.trans[0] + torch.tensor([1.5, 0.0, -2.0]),
        torch.tensor([[turn.cos(), 0, turn.sin()], [0, 1, 0], [-turn.sin(), 0, turn.cos()]]),
    )
    rot6d = matrix_to_rot6d(rotmat)
    observed = (rot6d[:frames].expand(3, -1, -1, -1), trans[:frames].expand(3, -1, -1))
    motion = stage.sampler().sample_motions(
        torch.tensor([2, 2, 2]),
        torch.tensor([40, 40, 31]),
        observed=observed,
        generator=torch.Generator().manual_seed(0),
    )
    assert motion.rotmat.shape == (3, 40, 24, 3, 3)
    assert torch.equal(motion.rotmat[:, :frames], rot6d_to_matrix(observed[0]))
    assert torch.equal(motion.trans[:, :frames], observed[1])
    # the prefix is the encoding of the observed frames in the canonical frame
    steps = -(-frames // 2)
    rot, shift = canonical_frame(rotmat[None, :frames], trans[None, :frames])
    can_rot, can_trans = rotate_global(rotmat[None, :frames], trans[None, :frames], rot[:, None])
    can_trans = can_trans - shift[:, None]
    pad = steps * 2 - frames
    can_rot = torch.cat([can_rot, can_rot[:, -1:].expand(1, pad, -1, -1, -1)], 1)
    can_trans = torch.cat([can_trans, can_trans[:, -1:].expand(1, pad, -1)], 1)
    batch = MotionBatch(  # the frames filling the last step masked, as padding in training
        matrix_to_rot6d(can_rot),
        can_trans,
        torch.arange(steps * 2)[None] < frames,
        torch.tensor([2]),
        torch.tensor([frames]),
        torch.tensor([0]),
        20.0,
    )
    expected, _ = stage.vq.encode(batch)
    assert torch.equal(motion.indices[:, :steps], expected.expand(3, -1, -1))
    # the continuation is put where the observed frames are (not at the canonical origin)
    gap = (motion.trans[:, frames] - observed[1][:, -1]).norm(dim=-1)
    assert gap.max() < 1.0
    if frames > 1:
        with pytest.raises(ConfigError, match="observed frames exceed the shortest length"):
            stage.sampler().sample_motions(
                torch.tensor([2]),
                torch.tensor([frames - 1]),
                observed=(observed[0][:1], observed[1][:1]),
            )


@pytest.mark.parametrize("model", ["paper", "official"])
def test_paper_and_official_priors_take_a_training_step(compose_cfg, model):
    cfg = compose_cfg("train", ["stage=prior", f"model={model}"])
    OmegaConf.resolve(cfg)
    net = to_primitive(cfg.model.prior)
    net.pop("_target_")
    gpt = MotionGPT(2, 256, 12, **net).train()
    indices = torch.randint(0, 256, (2, 32, 2))
    loss = masked_nll(
        gpt(indices, torch.tensor([0, 3]), torch.tensor([64, 50])),
        indices,
        torch.ones(2, 32, dtype=torch.bool),
    ).mean()
    loss.backward()
    assert torch.isfinite(loss) and gpt.tok_emb.weight.grad is not None
    expected_head = {"paper": "AutoregressiveHead", "official": "IndependentHeads"}[model]
    assert type(gpt.head).__name__ == expected_head
    assert cfg.stage.module.optim.lr == {"paper": 5e-5, "official": 1e-5}[model]
    assert (ROOT / "conf" / "model" / f"{model}.yaml").is_file()


@pytest.mark.slow
def test_forecast_ade_does_not_jump_where_the_observed_frames_end_mid_step(
    tmp_path_factory, cache_dir
):
    """At f=4, 11 observed frames end inside a latent step: its padding is masked, so the
    ADE at N=11 lies within noise of the interpolation of N=10 and N=12 (with the padding
    encoded as a frozen pose it would stand apart on a trained model; a model trained for
    a test's seconds only bounds it)."""
    from posegpt.evaluation.protocol import run_forecast_protocol
    from tests.conftest import TINY_VQ, prior_overrides, train_in

    root = tmp_path_factory.mktemp("forecast_f4")
    train_in(root / "vq", cache_dir, [*TINY_VQ, "model.vq.downsample=4", "trainer.max_epochs=3"])
    vq_ckpt = root / "vq" / "run" / "checkpoints" / "last.ckpt"
    overrides = [*prior_overrides(vq_ckpt), "logger=none", f"stage.module.token_cache_dir={root}"]
    train_in(root / "prior", cache_dir, overrides)
    stage, config = load_stage(root / "prior" / "run" / "checkpoints" / "last.ckpt")
    assert stage.vq.net.downsample == 4
    dataset = build_datamodule(config["data"]).dataset("val")
    ade = {}
    for n in (10, 11, 12):
        result = run_forecast_protocol(
            stage.sampler().forecaster(),
            dataset,
            observed_frames=n,
            samples_per_input=5,
            repetitions=5,
            batch_size=64,
            distance="joint",
        )
        ade[n] = result.metrics["ade"]
    noise = sum(a["ci95"] for a in ade.values())
    assert abs(ade[11]["mean"] - (ade[10]["mean"] + ade[12]["mean"]) / 2) < noise


def test_a_fit_has_no_module_in_eval_mode_and_leaves_the_frozen_vq_as_it_was(
    tiny_vq_ckpt, tmp_path, recwarn
):
    """The frozen VQ's mode follows the stage's (so Lightning finds no module left in eval
    mode, and no warnings filter is needed), while every use of it runs in eval mode: its
    weights and codebook statistics come out of a fit unchanged."""
    import warnings

    import lightning as L

    before = list(warnings.filters)
    _, config = load_stage(tiny_vq_ckpt)
    for tokens in ("cache", "online"):
        stage = PriorStage(
            TINY_PRIOR, str(tiny_vq_ckpt), num_classes=12, token_cache_dir=str(tmp_path)
        )
        assert stage.vq.training and stage.vq.net.training
        frozen = {k: v.clone() for k, v in stage.vq.state_dict().items()}
        trainer = L.Trainer(
            accelerator="cpu",
            max_steps=2,
            limit_val_batches=1,
            num_sanity_val_steps=0,
            logger=False,
            enable_checkpointing=False,
            enable_progress_bar=False,
            enable_model_summary=False,
            default_root_dir=tmp_path,
        )
        trainer.fit(stage, datamodule=build_datamodule({**config["data"], "tokens": tokens}))
        for key, value in stage.vq.state_dict().items():
            assert torch.equal(value, frozen[key]), (tokens, key)
    assert warnings.filters == before
    assert not [w for w in recwarn if "in eval mode" in str(w.message)]
