/* A narrow network's first convolution and the 2 x 2 maxpool after it, in one pass, for
   csc.detect.conv_pool.

   YOLOv3-tiny at 608 px starts with a 3 x 3 convolution of the RGB image into 16 channels
   (608 x 608 x 16 floats: 24 MB) and pools it to 304 x 304. oneDNN writes those 24 MB and
   the maxpool reads them back: both bound by memory. Here each pooled pixel's 2 x 2 window
   of convolution outputs is computed from the 4 x 4 input patch under it, in registers,
   and only the maximum is written. The maximum is taken before the bias and the activation:
   adding a constant and a leaky ReLU (slope >= 0) are both increasing, so they commute with
   it.

   Layouts are channels-last, float32, one frame:
     image   (height, width, channels), height and width even
     weight  (3, 3, channels, filters): [ky][kx][c][k]
     pooled  (height / 2, width / 2, filters)
   filters is a multiple of BLOCK; the image is zero-padded by one pixel on every side. */

#include <stddef.h>
#include <string.h>

#define BLOCK 16 /* filters computed at a time: one AVX-512 register, two AVX2 ones */
#define MAX_CHANNELS 4

/* The larger of A and B, NaN where either is (as torch's maximum). */
static inline float max_nan(float a, float b) { return a > b || a != a ? a : b; }

/* The 4 x 4 input patch whose top-left pixel is (TOP, LEFT), zero outside the image, into
   PATCH (4 rows of 4 pixels of CHANNELS values): for the pooled pixels at the borders. */
static void gather_patch(const float *image, int height, int width, int channels, int top,
                         int left, float *patch) {
    for (int i = 0; i < 4; i++) {
        for (int j = 0; j < 4; j++) {
            int row = top + i, col = left + j;
            int inside = row >= 0 && row < height && col >= 0 && col < width;
            for (int c = 0; c < channels; c++) {
                patch[(i * 4 + j) * channels + c] =
                    inside ? image[((size_t)row * width + col) * channels + c] : 0.0f;
            }
        }
    }
}

/* The largest of the 2 x 2 convolution outputs over the 4 x 4 patch at BASE (rows ROW
   floats apart, pixels CHANNELS apart) for filters K0 .. K0 + BLOCK, into BEST. */
static inline __attribute__((always_inline)) void window_max(
    const float *base, size_t row, const float *restrict weight, int channels, int filters,
    int k0, float best[BLOCK]) {
    float acc[4][BLOCK];
    memset(acc, 0, sizeof acc);
    for (int ky = 0; ky < 3; ky++) {
        for (int kx = 0; kx < 3; kx++) {
            const float *p = base + ky * row + (size_t)kx * channels;
            for (int c = 0; c < channels; c++) {
                const float *w = weight + ((size_t)(ky * 3 + kx) * channels + c) * filters + k0;
                float a0 = p[c], a1 = p[channels + c], a2 = p[row + c];
                float a3 = p[row + channels + c];
#pragma omp simd
                for (int k = 0; k < BLOCK; k++) {
                    acc[0][k] += a0 * w[k];
                    acc[1][k] += a1 * w[k];
                    acc[2][k] += a2 * w[k];
                    acc[3][k] += a3 * w[k];
                }
            }
        }
    }
#pragma omp simd
    for (int k = 0; k < BLOCK; k++) {
        best[k] = max_nan(max_nan(acc[0][k], acc[1][k]), max_nan(acc[2][k], acc[3][k]));
    }
}

/* Pooled row R of csc_conv_pool (below); inlined for each number of CHANNELS, so
   that the loops over the patch unroll. */
static inline __attribute__((always_inline)) void conv_pool_row(
    const float *restrict image, const float *restrict weight, const float *restrict bias,
    float *restrict pooled, int height, int width, int channels, int filters, float slope,
    int activate, int r) {
    int out_w = width / 2;
    float patch[4 * 4 * MAX_CHANNELS];
    float best[BLOCK];
    for (int q = 0; q < out_w; q++) {
        int top = 2 * r - 1, left = 2 * q - 1;
        const float *base = patch;
        size_t row = (size_t)4 * channels;
        if (top >= 0 && left >= 0 && top + 4 <= height && left + 4 <= width) {
            base = image + ((size_t)top * width + left) * channels; /* inside: no copy */
            row = (size_t)width * channels;
        } else {
            gather_patch(image, height, width, channels, top, left, patch);
        }
        float *out = pooled + ((size_t)r * out_w + q) * filters;
        for (int k0 = 0; k0 < filters; k0 += BLOCK) {
            window_max(base, row, weight, channels, filters, k0, best);
#pragma omp simd
            for (int k = 0; k < BLOCK; k++) {
                float v = best[k] + bias[k0 + k];
                out[k0 + k] = activate && v < 0 ? v * slope : v;
            }
        }
    }
}

/* POOLED = maxpool 2 x 2 / 2 of activate(conv 3 x 3 / 1, padding 1, of IMAGE + BIAS);
   ACTIVATE: leaky ReLU of SLOPE (0 for ReLU), else linear. CHANNELS <= MAX_CHANNELS. */
void csc_conv_pool(const float *restrict image, const float *restrict weight,
                   const float *restrict bias, float *restrict pooled, int height, int width,
                   int channels, int filters, float slope, int activate, int threads) {
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int r = 0; r < height / 2; r++) {
        switch (channels) { /* a constant in each call: the compiler unrolls each */
        case 1:
            conv_pool_row(image, weight, bias, pooled, height, width, 1, filters, slope,
                           activate, r);
            break;
        case 2:
            conv_pool_row(image, weight, bias, pooled, height, width, 2, filters, slope,
                           activate, r);
            break;
        case 3:
            conv_pool_row(image, weight, bias, pooled, height, width, 3, filters, slope,
                           activate, r);
            break;
        default:
            conv_pool_row(image, weight, bias, pooled, height, width, 4, filters, slope,
                           activate, r);
            break;
        }
    }
}
