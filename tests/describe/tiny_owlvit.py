"""A tiny random OWL-ViT written with transformers' own classes, for plumbing tests offline.

Real weights are never downloaded; this folder has the layout of a real one
(config.json, model.safetensors, processor and tokenizer files) so the owlvit
describer loads it exactly as it loads ``google/owlvit-base-patch32``. Its
detections are random: tests check the contract, not what it sees.
"""

from __future__ import annotations

from pathlib import Path


def write_tiny_owlvit(folder: Path) -> Path:
    import torch
    from tokenizers.pre_tokenizers import ByteLevel
    from transformers import CLIPTokenizer, OwlViTConfig, OwlViTForObjectDetection, OwlViTProcessor
    from transformers.models.owlvit import OwlViTImageProcessorPil

    chars = sorted(ByteLevel.alphabet())
    vocab = {c: i for i, c in enumerate(chars)}
    vocab.update({c + "</w>": len(chars) + i for i, c in enumerate(chars)})
    bos, eos = len(vocab), len(vocab) + 1
    vocab.update({"<|startoftext|>": bos, "<|endoftext|>": eos})
    text = {
        "vocab_size": len(vocab),
        "hidden_size": 32,
        "intermediate_size": 37,
        "num_hidden_layers": 1,
        "num_attention_heads": 2,
        "max_position_embeddings": 64,
        "bos_token_id": bos,
        "eos_token_id": eos,
        "pad_token_id": eos,
    }
    vision = {
        "hidden_size": 32,
        "intermediate_size": 37,
        "num_hidden_layers": 1,
        "num_attention_heads": 2,
        "image_size": 64,
        "patch_size": 16,
    }
    torch.manual_seed(0)
    cfg = OwlViTConfig(text_config=text, vision_config=vision, projection_dim=32)
    model = OwlViTForObjectDetection(cfg).eval()
    size = {"height": 64, "width": 64}
    processor = OwlViTProcessor(
        image_processor=OwlViTImageProcessorPil(size=size, crop_size=size),
        tokenizer=CLIPTokenizer(vocab=vocab, merges=[], model_max_length=64),
    )
    folder.mkdir(parents=True, exist_ok=True)
    model.save_pretrained(folder)
    processor.save_pretrained(folder)
    return folder
