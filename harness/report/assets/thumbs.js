/* Click a thumbnail (img.thumb) to enlarge it (up to 4x its natural size, nearest-neighbour, never wider
 * than the page); click again to shrink it back. */
(function () {
  "use strict";
  document.querySelectorAll("img.thumb").forEach(function (img) {
    img.title = "click to enlarge";
    img.addEventListener("click", function () {
      if (img.dataset.small !== undefined) {
        img.style.width = img.dataset.small; delete img.dataset.small; img.classList.remove("big");
      } else {
        img.dataset.small = img.style.width;
        var room = document.body.clientWidth - 40;
        img.style.width = Math.min(img.naturalWidth * 4, Math.max(room, img.naturalWidth)) + "px";
        img.classList.add("big");
      }
    });
  });
})();
