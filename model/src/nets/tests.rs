use super::*;

fn device() -> Device {
    Device::flex()
}

#[test]
fn encoder_and_decoder_shapes_for_both_grids_and_architectures() {
    let d = device();
    for side in [64, 128] {
        for arch in [Architecture::Spatial, Architecture::Vit] {
            let x = Tensor::<4>::zeros([2, 1, side, side], &d);
            let z = Encoder::new(arch, side, &d).forward(x);
            assert_eq!(z.dims(), [2, LATENT_CHANNELS, 8, 8], "{arch:?} {side}");
            let y = Decoder::new(arch, side, &d).forward(z.clone());
            assert_eq!(y.dims(), [2, 1, side, side], "{arch:?} {side}");
            assert_eq!(embedding(z).dims(), [2, LATENT_CHANNELS * 64]);
        }
    }
}

#[test]
fn temporal_shapes_and_untrained_fusion_equals_windowing() {
    let d = device();
    for n in [3, 5, 7] {
        let window = Tensor::<5>::random(
            [2, n, LATENT_CHANNELS, 8, 8],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &d,
        );
        let fused = TemporalFusion::new(n, &d).forward(window.clone());
        assert_eq!(fused.dims(), [2, LATENT_CHANNELS, 8, 8]);
        let avg = windowing(window);
        let diff = (fused - avg).abs().max().into_scalar::<f32>();
        assert!(diff < 1e-6, "N = {n}: {diff}");
    }
}

#[test]
fn early_fusion_and_unet_shapes() {
    let d = device();
    let frames = Tensor::<4>::zeros([2, 5, 64, 64], &d);
    let z = EarlyFusionEncoder::new(64, 5, &d).forward(frames);
    assert_eq!(z.dims(), [2, LATENT_CHANNELS, 8, 8]);
    let x = Tensor::<4>::zeros([2, 1, 64, 64], &d);
    assert_eq!(UNet::new(64, &d).forward(x).dims(), [2, 1, 64, 64]);
}

#[test]
fn patches_round_trip() {
    let d = device();
    let x = Tensor::<4>::random([1, 1, 16, 16], burn::tensor::Distribution::Default, &d);
    let p = patches(x.clone(), 2);
    assert_eq!(p.dims(), [1, 64, 4]);
    // The first patch is the top-left 2 × 2 block, row-major.
    let xv = x.to_data().try_to_vec::<f32>().expect("f32");
    let pv = p.clone().to_data().try_to_vec::<f32>().expect("f32");
    assert_eq!(&pv[..4], &[xv[0], xv[1], xv[16], xv[17]]);
    let back = unpatch(p, 2, 16, 16);
    assert_eq!(back.into_data(), x.into_data());
}
