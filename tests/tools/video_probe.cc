// Test helper: reads a video with cv::VideoCapture (FFmpeg) and prints
//   frames=N width=W height=H
//   pixel=B G R        (frame 0 at (x, y), when x and y are given)
// Exit 1 if the file cannot be opened or holds no frame.
#include <cstdio>
#include <cstdlib>
#include <opencv2/core.hpp>
#include <opencv2/videoio.hpp>

int main(int argc, char** argv) {
  if (argc != 2 && argc != 4) {
    std::fprintf(stderr, "usage: video_probe FILE [x y]\n");
    return 2;
  }
  cv::VideoCapture cap(argv[1], cv::CAP_FFMPEG);
  if (!cap.isOpened()) {
    std::fprintf(stderr, "video_probe: cannot open %s\n", argv[1]);
    return 1;
  }
  cv::Mat first, m;
  int n = 0;
  while (cap.read(m)) {
    if (n == 0) first = m.clone();
    ++n;
  }
  if (n == 0) {
    std::fprintf(stderr, "video_probe: %s holds no frame\n", argv[1]);
    return 1;
  }
  std::printf("frames=%d width=%d height=%d\n", n, first.cols, first.rows);
  if (argc == 4) {
    const int x = std::atoi(argv[2]), y = std::atoi(argv[3]);
    if (x < 0 || y < 0 || x >= first.cols || y >= first.rows) {
      std::fprintf(stderr, "video_probe: pixel (%d, %d) outside the %d x %d frame\n", x, y, first.cols, first.rows);
      return 1;
    }
    const cv::Vec3b p = first.at<cv::Vec3b>(y, x);
    std::printf("pixel=%d %d %d\n", p[0], p[1], p[2]);
  }
  return 0;
}
