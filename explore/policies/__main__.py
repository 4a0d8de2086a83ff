from explore.policies import main

main()
