/* Winograd F(4x4, 3x3) tile transforms for csc.detect.winograd, each in one pass.

   The torch path computes B^T d B and A^T m A as batched 6 x 6 matrix products with strided
   copies between them: four passes over memory per transform. Here each tile is read once,
   transformed in registers and the caches, and written once; the output transform also
   crops, joins the 4 x 4 blocks and applies the activation. The matrices are Lavin & Gray's
   (points 0, +-1, +-2), written out as the adds and shifts they are:

     B^T = [4  0 -5  0  1  0]        A^T = [1  1  1  1  1  0]
           [0 -4 -4  1  1  0]              [0  1 -1  2 -2  0]
           [0  4 -4 -1  1  0]              [0  1  1  4  4  0]
           [0 -2 -1  2  1  0]              [0  1 -1  8 -8  1]
           [0  2 -1 -2  1  0]
           [0  4  0 -5  0  1]

   Layouts are channels-last (the channel index fastest), float32, one frame:
     image    (height, width, channels)
     tiles    (tiles_h, tiles_w, 36, channels), position a * 6 + b
     products (tiles_h, tiles_w, 36, filters)
   Work is split over tiles with OpenMP, in the process's one OpenMP runtime (torch's). */

#include <stddef.h>
#include <string.h>

#define OUT_PX 4
#define TILE_PX 6
#define BLOCK 64 /* channels transformed at a time: a tile's block stays in L1 */

/* OUT[a][c] = sum_i B^T[a][i] IN[i][c] for N channels: B^T applied along one axis of a
   tile, six rows of channels in and out (the pointers never overlap). */
static inline void input_transform(const float *in[TILE_PX], float *out[TILE_PX], int n) {
#pragma omp simd
    for (int c = 0; c < n; c++) {
        float d0 = in[0][c], d1 = in[1][c], d2 = in[2][c], d3 = in[3][c], d4 = in[4][c],
              d5 = in[5][c];
        out[0][c] = 4 * d0 - 5 * d2 + d4;
        out[1][c] = -4 * (d1 + d2) + d3 + d4;
        out[2][c] = 4 * (d1 - d2) - d3 + d4;
        out[3][c] = 2 * (d3 - d1) - d2 + d4;
        out[4][c] = 2 * (d1 - d3) - d2 + d4;
        out[5][c] = 4 * d1 - 5 * d3 + d5;
    }
}

/* B^T d B of one tile's channels C0 .. C0 + N, D its 6 x 6 pixels (a zero block outside the
   image), into the tile's 36 positions OUT (stride CHANNELS): B^T down each column j
   (into v[j]), then along each row a of the result. */
static inline void input_tile(const float *d[TILE_PX][TILE_PX], float *out, int channels,
                              int n) {
    float v[TILE_PX][TILE_PX * BLOCK]; /* v[j][a * BLOCK + c]: column j after B^T */
    const float *in[TILE_PX];
    float *to[TILE_PX];
    for (int j = 0; j < TILE_PX; j++) {
        for (int i = 0; i < TILE_PX; i++) {
            in[i] = d[i][j];
            to[i] = &v[j][i * BLOCK];
        }
        input_transform(in, to, n);
    }
    for (int a = 0; a < TILE_PX; a++) {
        for (int j = 0; j < TILE_PX; j++) {
            in[j] = &v[j][a * BLOCK];
            to[j] = out + (size_t)(a * TILE_PX + j) * channels;
        }
        input_transform(in, to, n);
    }
}

/* The tiles (stride 4, 6 x 6, the image zero-padded by one pixel before and as needed
   after) of IMAGE, transformed: B^T d B for every tile and channel. */
void csc_winograd_input_tiles(const float *restrict image, float *restrict tiles, int height,
                              int width, int channels, int tiles_h, int tiles_w, int threads) {
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int t = 0; t < tiles_h * tiles_w; t++) {
        int top = (t / tiles_w) * OUT_PX - 1, left = (t % tiles_w) * OUT_PX - 1;
        float zeros[BLOCK] = {0};
        for (int c0 = 0; c0 < channels; c0 += BLOCK) {
            int n = channels - c0 < BLOCK ? channels - c0 : BLOCK;
            const float *d[TILE_PX][TILE_PX];
            for (int i = 0; i < TILE_PX; i++) {
                for (int j = 0; j < TILE_PX; j++) {
                    int row = top + i, col = left + j;
                    int inside = row >= 0 && row < height && col >= 0 && col < width;
                    d[i][j] = inside ? image + ((size_t)row * width + col) * channels + c0 : zeros;
                }
            }
            input_tile(d, tiles + (size_t)t * 36 * channels + c0, channels, n);
        }
    }
}

/* A^T m A of one tile's filters K0 .. K0 + N, M its 36 positions (stride FILTERS), as
   BLOCKS[p][q * BLOCK + k], activated (ACTIVATE: leaky ReLU of SLOPE; else linear). */
static inline void output_tile(const float *restrict m, float blocks[OUT_PX][OUT_PX * BLOCK],
                               int filters, int n, float slope, int activate) {
    float w[TILE_PX][OUT_PX * BLOCK]; /* w[b][p * BLOCK + k]: column b after A^T */
    for (int b = 0; b < TILE_PX; b++) {
        for (int k = 0; k < n; k++) {
            float m0 = m[(0 * TILE_PX + b) * filters + k], m1 = m[(1 * TILE_PX + b) * filters + k];
            float m2 = m[(2 * TILE_PX + b) * filters + k], m3 = m[(3 * TILE_PX + b) * filters + k];
            float m4 = m[(4 * TILE_PX + b) * filters + k], m5 = m[(5 * TILE_PX + b) * filters + k];
            w[b][0 * BLOCK + k] = m0 + m1 + m2 + m3 + m4;
            w[b][1 * BLOCK + k] = m1 - m2 + 2 * (m3 - m4);
            w[b][2 * BLOCK + k] = m1 + m2 + 4 * (m3 + m4);
            w[b][3 * BLOCK + k] = m1 - m2 + 8 * (m3 - m4) + m5;
        }
    }
    for (int p = 0; p < OUT_PX; p++) {
        for (int k = 0; k < n; k++) {
            float w0 = w[0][p * BLOCK + k], w1 = w[1][p * BLOCK + k], w2 = w[2][p * BLOCK + k];
            float w3 = w[3][p * BLOCK + k], w4 = w[4][p * BLOCK + k], w5 = w[5][p * BLOCK + k];
            float y[OUT_PX] = {
                w0 + w1 + w2 + w3 + w4,
                w1 - w2 + 2 * (w3 - w4),
                w1 + w2 + 4 * (w3 + w4),
                w1 - w2 + 8 * (w3 - w4) + w5,
            };
            for (int q = 0; q < OUT_PX; q++) {
                blocks[p][q * BLOCK + k] = activate && y[q] < 0 ? y[q] * slope : y[q];
            }
        }
    }
}

/* The output IMAGE (height, width, filters) of PRODUCTS: each tile's 4 x 4 block A^T m A,
   cropped to the image and activated (ACTIVATE: leaky ReLU of SLOPE, 0 for ReLU; else
   linear). The bias is in the products already. */
void csc_winograd_output_blocks(const float *restrict products, float *restrict image,
                                int height, int width, int filters, int tiles_h, int tiles_w,
                                float slope, int activate, int threads) {
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int t = 0; t < tiles_h * tiles_w; t++) {
        int top = (t / tiles_w) * OUT_PX, left = (t % tiles_w) * OUT_PX;
        int rows = height - top < OUT_PX ? height - top : OUT_PX;
        int cols = width - left < OUT_PX ? width - left : OUT_PX;
        float blocks[OUT_PX][OUT_PX * BLOCK];
        for (int k0 = 0; k0 < filters; k0 += BLOCK) {
            int n = filters - k0 < BLOCK ? filters - k0 : BLOCK;
            output_tile(products + (size_t)t * 36 * filters + k0, blocks, filters, n, slope,
                        activate);
            for (int p = 0; p < rows; p++) {
                for (int q = 0; q < cols; q++) {
                    float *o = image + ((size_t)(top + p) * width + left + q) * filters + k0;
                    memcpy(o, &blocks[p][q * BLOCK], (size_t)n * sizeof(float));
                }
            }
        }
    }
}
